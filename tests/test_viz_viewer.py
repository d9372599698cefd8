"""The HTML viewer: its data matches our kinematics, it is offline, and it draws in Chromium."""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import re

import numpy as np
import pytest
from browser import load_page
from test_data_dataset import random_grasps

from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.objects import load_object
from equigrasp.viz.viewer import (
    MAX_GRASPS,
    report_results,
    screenshot_is_blank,
    viewer_data,
    viewer_html,
    write_viewer,
)

pytestmark = pytest.mark.usefixtures("one_thread")
OBJECT = "primitives/sphere_r040"


@pytest.fixture(scope="module")
def scene():
    return random_grasps("shadow", OBJECT, 6, seed=3), load_object(OBJECT).mesh


def test_link_poses_are_our_forward_kinematics(scene):
    grasps, mesh = scene
    data = viewer_data(grasps, mesh)
    hand = get_hand("shadow")
    links = [entry["name"] for entry in data["links"]]
    assert links == list(hand.link_meshes())
    T = hand.forward_kinematics(grasps.rotation.double(), grasps.translation.double(), grasps.joints.double())
    for b in (0, 5):
        for i, name in enumerate(links):
            column_major = np.array(data["poses"][b][i]).reshape(4, 4).T
            np.testing.assert_allclose(column_major, T[b, hand.link_index(name)].numpy(), atol=2e-6)
    vertices = np.frombuffer(base64.b64decode(data["object"]["vertices"]), "<f4").reshape(-1, 3)
    faces = np.frombuffer(base64.b64decode(data["object"]["faces"]), "<u4").reshape(-1, 3)
    np.testing.assert_allclose(vertices, mesh.vertices, atol=1e-6)
    assert faces.max() < len(vertices) and len(faces) == len(mesh.faces)


def test_results_are_checked_and_made_json_safe(scene):
    grasps, mesh = scene
    data = viewer_data(grasps, mesh, results={"success": np.array([1, 0, 1, 0, 0, 1], bool),
                                               "penetration_mm": [1.0, float("nan"), 2, 3, 4, 5]})
    assert data["results"]["success"] == [True, False, True, False, False, True]
    assert data["results"]["penetration_mm"][1] is None
    json.dumps(data, allow_nan=False)
    with pytest.raises(InvalidInputError, match="3 values for 6 grasps"):
        viewer_data(grasps, mesh, results={"success": [True, False, True]})
    with pytest.raises(InvalidInputError, match=f"at most {MAX_GRASPS}"):
        viewer_data(random_grasps("shadow", OBJECT, MAX_GRASPS + 1, seed=0), mesh)
    with pytest.raises(InvalidInputError, match="no grasps"):
        viewer_data(grasps[:0], mesh)


def test_the_page_is_one_offline_file(scene):
    grasps, mesh = scene
    html = viewer_html(dataclasses.replace(grasps, object_id="<!--<script>"), mesh, title="a <test> page")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html), "the page loads something remote"
    assert "a &lt;test&gt; page" in html
    payload = re.search(r'<script id="grasp-data" type="application/json">(.*?)</script>', html, re.S).group(1)
    assert "<" not in payload and json.loads(payload)["object"]["name"] == "<!--<script>"


def test_report_results_reads_an_eval_report(tmp_path):
    report = {"objects": [{"per_grasp": {"success": [True, False], "penetration_mm": [0.5, 1.5]}}]}
    (tmp_path / "report.json").write_text(json.dumps(report))
    assert report_results(tmp_path / "report.json")["success"] == [True, False]
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InvalidInputError, match="not an equigrasp report.json"):
        report_results(tmp_path / "bad.json")


def test_blank_screenshots_are_recognised(tmp_path):
    from PIL import Image

    Image.new("RGB", (40, 30), (255, 255, 255)).save(tmp_path / "flat.png")
    picture = np.full((30, 40, 3), 255, np.uint8)
    picture[10:20, 10:30] = (200, 120, 40)
    Image.fromarray(picture).save(tmp_path / "drawn.png")
    assert screenshot_is_blank(tmp_path / "flat.png")
    assert not screenshot_is_blank(tmp_path / "drawn.png")


@pytest.mark.slow
def test_the_page_draws_in_headless_chromium(tmp_path, scene):
    grasps, mesh = scene
    path = write_viewer(tmp_path / "viewer.html", grasps, mesh,
                        results={"success": [True, False] * 3, "penetration_mm": [0.1] * 6})
    status, errors, png = load_page(path.resolve().as_uri(), tmp_path)
    assert (status, errors) == ("ready", "")
    assert not screenshot_is_blank(png)
    # the 3-D canvas, not only the side panel, has the object's orange in it
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)[:, 300:]
    orange = (pixels[..., 0] > 150) & (pixels[..., 1] > 70) & (pixels[..., 1] < 190) & (pixels[..., 2] < 110)
    assert orange.mean() > 0.002, f"{orange.mean():.4f} of the canvas is object-coloured"
    green = (pixels[..., 1] > pixels[..., 0] + 25) & (pixels[..., 1] > pixels[..., 2] + 15)  # grasp 0 passes
    assert green.mean() > 0.002, f"{green.mean():.4f} of the canvas is hand-coloured"


@pytest.mark.slow
def test_a_cloud_is_drawn_as_dots(tmp_path, scene):
    grasps, mesh = scene
    path = write_viewer(tmp_path / "cloud.html", grasps, np.asarray(mesh.sample(3000)))
    status, errors, png = load_page(path.resolve().as_uri(), tmp_path)
    assert (status, errors) == ("ready", "") and not screenshot_is_blank(png)


@pytest.mark.slow
def test_a_failing_page_reports_its_error(tmp_path, scene):
    grasps, mesh = scene
    html = viewer_html(grasps, mesh).replace('"poses": ', '"poses": not-json ', 1)
    (tmp_path / "broken.html").write_text(html)
    status, errors, _ = load_page((tmp_path / "broken.html").resolve().as_uri(), tmp_path)
    assert status == "error" and "JSON" in errors
