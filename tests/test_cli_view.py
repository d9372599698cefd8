"""``equigrasp view``: pages from grasp files and shards, results found beside them; ``--live``."""

from __future__ import annotations

import socket
import urllib.request

import h5py
import numpy as np
import pytest
from test_data_dataset import random_grasps

from equigrasp.cli import main
from equigrasp.cli.view import file_results
from equigrasp.hands import get_hand
from equigrasp.objects import load_object

pytestmark = pytest.mark.usefixtures("one_thread")
OBJECT = "primitives/sphere_r040"


@pytest.fixture()
def grasp_file(tmp_path):
    path = tmp_path / "g.h5"
    random_grasps("shadow", OBJECT, 5, seed=1).save(path)
    return path


def _payload(page: str) -> str:
    return page[page.index('id="grasp-data"'):]


def test_view_writes_a_page_beside_the_file(grasp_file, capsys):
    assert main(["view", str(grasp_file), "--num", "3"]) == 0
    assert "wrote" in capsys.readouterr().out
    page = grasp_file.with_suffix(".html").read_text()
    assert '"hand": "shadow"' in _payload(page) and '"results": {}' in _payload(page)


def test_shard_labels_are_the_results(grasp_file, tmp_path):
    with h5py.File(grasp_file, "a") as f:
        f["labels/success"] = np.array([1, 0, 0, 1, 1], bool)
        f["metrics/penetration"] = np.array([0.001, 0.002, 0.0, 0.0, 0.004])
    results = file_results(grasp_file, None)
    assert results["success"] == [True, False, False, True, True]
    np.testing.assert_allclose(results["penetration_mm"], [1, 2, 0, 0, 4])
    assert main(["view", str(grasp_file), "--out", str(tmp_path / "p.html")]) == 0
    assert '"success": [true, false, false, true, true]' in _payload((tmp_path / "p.html").read_text())


def test_view_refuses_a_report_of_another_file(grasp_file, tmp_path, capsys):
    (tmp_path / "r.json").write_text('{"objects": [{"per_grasp": {"success": [true, false]}}]}')
    assert main(["view", str(grasp_file), "--report", str(tmp_path / "r.json")]) == 2
    assert "2 entries for 5 grasps" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.h5")]) == 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_live_viewer_serves_and_moves_the_hand(grasp_file):
    pytest.importorskip("viser")
    from equigrasp.grasp import Grasp
    from equigrasp.viz.live import LiveViewer

    grasps = Grasp.load(grasp_file)
    viewer = LiveViewer(grasps, load_object(OBJECT).mesh, results={"success": [True] * 5}, port=_free_port())
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{viewer.port}/", timeout=20) as response:
            assert response.status == 200 and b"<html" in response.read().lower()
        viewer.show(3)
        hand = get_hand("shadow")
        T = hand.forward_kinematics(grasps.rotation.double(), grasps.translation.double(), grasps.joints.double())
        name = next(iter(viewer.handles))
        np.testing.assert_allclose(viewer.handles[name].position, T[3, hand.link_index(name), :3, 3].numpy(), atol=1e-6)
        assert viewer.current == 3 and "grasp 3" in viewer.text.content
    finally:
        viewer.stop()


def test_grasps_of_a_file_need_the_file_and_clouds_are_shown(tmp_path, capsys):
    import dataclasses

    from equigrasp.grasp import Grasp

    path = tmp_path / "g.h5"
    dataclasses.replace(random_grasps("shadow", OBJECT, 3, seed=1), object_id="file/ball").save(path)
    assert main(["view", str(path)]) == 2
    assert "pass it with --object PATH" in capsys.readouterr().err
    points = load_object(OBJECT).mesh.sample(2000) * 1000.0  # a cloud in millimetres
    np.save(tmp_path / "ball.npy", points)
    assert main(["view", str(path), "--object", str(tmp_path / "ball.npy"), "--num", "2"]) == 0
    page = path.with_suffix(".html").read_text()
    assert '"points": "' in _payload(page) and len(Grasp.load(path)) == 3
    assert main(["view", str(path), "--object", str(tmp_path / "ball.npy"), "--num", "0"]) == 2
