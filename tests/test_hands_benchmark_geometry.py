"""The hand geometry DexGraspBench simulates (Menagerie's Shadow), swapped in by the dexgraspbench preset."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from extras import missing_hand_reason

from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.hands.benchmark_geometry import geom_name, load_benchmark_geometry
from equigrasp.sim import ShakeConfig, build_scene, get_preset, judge_grasps

BOX = "primitives/box_x060_y060_z060"
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


@pytest.fixture(scope="module")
def geometry(shadow):
    return load_benchmark_geometry(shadow.spec.benchmark_geometry)


def _in_palm(scene, data, xpos, xmat):
    palm = scene.palm_body
    Rp, tp = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    return Rp.T @ (xpos - tp), Rp.T @ xmat.reshape(3, 3)


def test_the_file_is_menageries_shadow(geometry):
    kinds = [g.kind for g in geometry.geoms]
    # Menagerie: 8 palm boxes, 4 knuckle cylinders, 8 proximal/middle capsules, the LF metacarpal
    # box, 5 fingertip meshes, the thumb's 3 spheres and 2 capsules
    assert (kinds.count("box"), kinds.count("cylinder"), kinds.count("capsule"), kinds.count("sphere"),
            kinds.count("mesh")) == (9, 4, 10, 3, 5)
    assert sorted(geometry.meshes) == ["f_distal_pst", "th_distal_pst"]
    for vertices, faces in geometry.meshes.values():
        hull = trimesh.Trimesh(vertices, faces)
        assert hull.is_watertight and hull.volume == pytest.approx(hull.convex_hull.volume, rel=1e-4)
        assert 0.015 < np.ptp(vertices, axis=0).max() < 0.04  # a fingertip: 2-4 cm long
    assert "mujoco-mjx==3.1.5" in geometry.source and "Apache-2.0" in geometry.source


def test_dexgraspbench_scene_collides_with_the_benchmark_geometry(shadow, geometry):
    bench, default = build_scene(shadow, BOX, "dexgraspbench"), build_scene(shadow, BOX, "default")
    model = bench.model
    names = [model.geom(int(g)).name for g in bench.hand_geoms]
    assert names == [geom_name(k) for k in range(len(geometry.geoms))]  # the primitives are out
    assert all(default.model.geom(int(g)).name.startswith("hand_collision_") for g in default.hand_geoms)
    # at q = 0 every geom sits where the file puts it, in the palm frame
    data = mujoco.MjData(model)
    bench.hand.set_state(data, np.eye(4), np.zeros(len(bench.joint_names)))
    mujoco.mj_kinematics(model, data)
    for k, g in enumerate(geometry.geoms):
        gid = model.geom(geom_name(k)).id
        pos, rot = _in_palm(bench, data, data.geom_xpos[gid], data.geom_xmat[gid])
        if g.mesh:  # MuJoCo re-centres a mesh on its inertial frame: compare the surface instead
            verts = model.mesh_vert[model.mesh_vertadr[model.geom_dataid[gid]]:][:model.mesh_vertnum[model.geom_dataid[gid]]]
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, np.asarray(g.quat))
            expected = geometry.meshes[g.mesh][0] @ R.reshape(3, 3).T + g.pos
            got = verts @ rot.T + pos
            assert np.abs(np.sort(got, axis=0) - np.sort(expected, axis=0)).max() < 1e-6
        else:
            assert pos == pytest.approx(g.pos, abs=1e-7)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, np.asarray(g.quat))
            assert np.abs(rot - R.reshape(3, 3)).max() < 1e-6
    # links moved to the benchmark's placement: the little finger's knuckle (1.8 mm) and thumb base
    for link in ("robot0:lfknuckle", "robot0:lfdistal", "robot0:thbase", "robot0:thdistal", "robot0:ffdistal"):
        b = model.body(link).id
        pos, _ = _in_palm(bench, data, data.xpos[b], data.xmat[b])
        assert pos == pytest.approx(geometry.links[link], abs=1e-7)
    assert model.nexclude == len(geometry.excludes) == 7


@pytest.mark.skipif(missing_hand_reason("panda") is not None, reason=str(missing_hand_reason("panda")))
def test_hands_without_benchmark_geometry_keep_their_primitives():
    scene = build_scene(get_hand("panda"), BOX, "dexgraspbench")
    assert all(scene.model.geom(int(g)).name.startswith("hand_collision_") for g in scene.hand_geoms)


def test_bad_hand_geometry_is_refused():
    with pytest.raises(InvalidInputError, match="hand_geometry.*primitives, benchmark"):
        ShakeConfig(hand_geometry="menagerie")


@pytest.mark.slow
def test_penetration_matches_dexgraspbench_on_shadow_v1_grasps(shadow):
    """DexGraspBench's own penetration of two shadow-v1 test grasps, measured by the real
    benchmark (bench/dexgraspbench_agreement.py, 2026-12-18): the benchmark geometry reproduces
    it to 0.05 mm, the primitives miss it by millimetres (the offset issue 18 explains)."""
    from equigrasp.data.shards import read_shard, shard_path

    dgb_mm = {("primitives/sphere_r030", 0): 2.670, ("primitives/box_x080_y080_z080", 4): 3.659}
    for (object_id, index), expected in dgb_mm.items():
        grasp = read_shard(shard_path(REPO / "datasets" / "shadow-v1", object_id)).grasp[[index]]
        bench = judge_grasps(grasp, object_id, "dexgraspbench", backend="serial")[0]
        primitives = judge_grasps(grasp, object_id, get_preset("dexgraspbench").replace(
            hand_geometry="primitives"), backend="serial")[0]
        assert 1e3 * bench.penetration == pytest.approx(expected, abs=0.05)
        assert abs(1e3 * primitives.penetration - expected) > 2.0
