"""The command line: listings, the demo, and one-line errors with exit status 2."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys

import pytest
from PIL import Image

from equigrasp import _assets
from equigrasp.cli import main
from equigrasp.errors import MissingExtraError
from extras import needs_hand


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_hands_json_lists_every_registered_hand(capsys):
    code, out, _ = run(capsys, "hands", "--json")
    assert code == 0
    rows = {row["name"]: row for row in json.loads(out)}
    assert list(rows) == ["shadow", "allegro", "leap", "panda"]
    shadow = rows["shadow"]
    assert shadow["dof"] == 24 and shadow["root_body"] == "robot0:hand mount"
    assert shadow["joint_names"][0] == "robot0:WRJ1" and len(shadow["joint_limits"]) == 24
    assert all(lo < hi for lo, hi in shadow["joint_limits"])
    for name, dof in (("allegro", 16), ("leap", 16), ("panda", 2)):
        if rows[name]["installed"]:
            assert rows[name]["dof"] == dof


def test_objects_lists_ids_with_sizes(capsys):
    code, out, _ = run(capsys, "objects", "--set", "primitives", "--json")
    assert code == 0
    rows = json.loads(out)
    assert len(rows) >= 20
    assert all(row["id"].startswith("primitives/") for row in rows)
    # graspable sizes: longest extent 4-20 cm
    assert all(0.04 - 1e-9 <= max(row["extents_m"]) <= 0.20 + 1e-9 for row in rows)
    code, out, _ = run(capsys, "objects")
    assert code == 0 and out.startswith(f"{len(rows)} objects in set 'primitives'")


def test_bad_input_gives_one_line_and_status_2(capsys):
    code, out, err = run(capsys, "objects", "--set", "kitchen")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "primitives" in err  # names the known sets
    code, _, err = run(capsys, "demo", "--hand", "robotiq", "--out", "unused")
    assert code == 2 and "registered hands: shadow" in err


def test_missing_extra_is_reported_with_the_install_command(capsys, monkeypatch):
    real = importlib.metadata.distribution

    def absent(name):  # as on a machine where the extra was never installed
        if name == "envpool-assets-mujoco-large":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", absent)
    from equigrasp.hands import get_hand

    get_hand.cache_clear()
    try:
        code, out, _ = run(capsys, "hands")
    finally:
        get_hand.cache_clear()
    assert code == 0
    assert "leap     not installed" in out and "pip install 'equigrasp[leap]'" in out
    assert "panda    not installed" in out and "pip install 'equigrasp[panda]'" in out
    assert "shadow   24 joints" in out


def test_asset_path_names_the_extra():
    with pytest.raises(MissingExtraError, match=r"pip install 'equigrasp\[shapes\]'"):
        _assets.asset_path("no-such-distribution-xyz", "x", extra="shapes")
    with pytest.raises(MissingExtraError, match="lacks no/such/file"):
        _assets.asset_path("envpool-assets", "no/such/file", extra=None)


def test_demo_samples_judges_and_writes_its_files(tmp_path, capsys):
    from equigrasp.grasp import Grasp

    code, out, _ = run(capsys, "demo", "--num", "8", "--out", str(tmp_path))
    assert code == 0
    assert "8 shadow grasps for primitives/cylinder_r030_h120" in out and "geodexgrasp-shadow" in out
    assert "success" in out and "penetration" in out and "wrote" in out
    grasps = Grasp.load(tmp_path / "grasps.h5")
    assert len(grasps) == 8 and grasps.object_id == "primitives/cylinder_r030_h120"
    assert bool((grasps.scores[:-1] >= grasps.scores[1:]).all()), "grasps are not best score first"
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["summary"]["n_grasps"] == 8 and 0.0 <= report["summary"]["success_rate"] <= 1.0
    assert len(report["objects"][0]["per_grasp"]["success"]) == 8
    assert "success rate" in (tmp_path / "report.md").read_text()
    assert 'data-status="loading"' in (tmp_path / "viewer.html").read_text()
    with Image.open(tmp_path / "best.png") as image:
        assert image.size[0] > 800 and len(image.convert("RGB").getcolors(maxcolors=1 << 20)) > 50
    assert not list(tmp_path.glob(".*")), "temporary files left behind"
    from equigrasp.cli.view import file_results

    assert file_results(tmp_path / "grasps.h5", None)["success"] == report["objects"][0]["per_grasp"]["success"]


@needs_hand("allegro")
def test_demo_names_the_hands_with_a_model(tmp_path, capsys):
    code, _, err = run(capsys, "demo", "--hand", "allegro", "--out", str(tmp_path))
    assert code == 2 and "no shipped geodexgrasp model for hand 'allegro'" in err and "geodexgrasp-shadow" in err


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "equigrasp.cli", "--version"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0 and result.stdout.startswith("equigrasp ")


@needs_hand("panda")
def test_import_command_converts_and_refuses_unknown_formats(tmp_path, capsys):
    import h5py
    import numpy as np

    source = tmp_path / "Mug_abc_0.01.h5"  # an ACRONYM file: one positive, one negative grasp
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, 3] = [0.0, 0.0, 0.05]
    with h5py.File(source, "w") as f:
        f["grasps/transforms"] = T
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1, 0])
        f["gripper/configuration"] = np.array([0.04])
        f["gripper/type"] = b"panda"
        f["object/file"] = b"meshes/Mug/abc.obj"
        f["object/scale"] = 0.01
    code, out, _ = run(capsys, "import", "acronym", str(source), "--out", str(tmp_path / "out"))
    assert code == 0, out
    files = sorted(p.name for p in (tmp_path / "out").glob("*.h5"))
    assert len(files) == 1
    code, _, err = run(capsys, "import", "graspnet1b", str(source), "--out", str(tmp_path / "o2"))
    assert code == 2 and "acronym" in err
