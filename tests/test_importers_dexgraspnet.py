"""DexGraspNet importer on fixtures written in DexGraspNet's own format (pickled object .npy)."""

from __future__ import annotations

import io
import os
import pickle
import subprocess
import sys

import numpy as np
import numpy.lib.format as npy_format
import pytest
import torch
from scipy.spatial.transform import Rotation

from equigrasp.data.importers import import_grasps
from equigrasp.data.importers.dexgraspnet import FINGER_JOINTS, euler_sxyz_to_matrix
from equigrasp.data.importers.safe_pickle import BYTES_PER_FILE_BYTE, allowed_global, load_npy
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand


def entry(rng, scale, **joints):
    """One DexGraspNet dataset dict: qpos (28 named floats) and scale."""
    euler = rng.uniform(-np.pi, np.pi, 3)
    qpos = {"WRJRx": float(euler[0]), "WRJRy": np.float64(euler[1]), "WRJRz": float(euler[2]),
            "WRJTx": float(rng.uniform(-0.2, 0.2)), "WRJTy": float(rng.uniform(-0.2, 0.2)),
            "WRJTz": float(rng.uniform(-0.2, 0.2))}
    qpos.update({n: 0.3 for n in FINGER_JOINTS})
    qpos["robot0:THJ0"] = -0.3  # its range is [-1.571, 0]
    qpos["robot0:THJ2"] = 0.1  # its range is [-0.209, 0.209]
    qpos.update(joints)
    return {"qpos": qpos, "scale": np.float64(scale), "E_pen": 0.0}


def save_like_dexgraspnet(path, entries):
    array = np.empty(len(entries), dtype=object)
    array[:] = entries
    np.save(path, array, allow_pickle=True)


@pytest.fixture()
def rng():
    return np.random.default_rng(0)


def test_palm_frame_and_joint_mapping(tmp_path, rng):
    entries = [entry(rng, 0.06, **{"robot0:FFJ3": -0.2, "robot0:LFJ4": 0.5, "robot0:THJ0": -1.0})
               for _ in range(5)]
    save_like_dexgraspnet(tmp_path / "core-mug-1a2b.npy", entries)
    grasps = import_grasps("dexgraspnet", tmp_path)
    g = grasps["core-mug-1a2b-scale0.0600"]
    hand = get_hand("shadow")
    names = hand.joint_names
    assert g.hand == "shadow" and g.joint_names == tuple(names) and len(g) == 5
    assert torch.all(g.joints[:, names.index("robot0:FFJ3")] == torch.tensor(-0.2))
    assert torch.allclose(g.joints[:, names.index("robot0:LFJ4")], torch.tensor(0.5))
    assert torch.allclose(g.joints[:, names.index("robot0:THJ0")], torch.tensor(-1.0))
    assert torch.all(g.joints[:, :2] == 0)  # no wrist joints in the source
    g.validate(hand.joint_limits)
    # the source root is the palm: our FK's palm must sit at WRJT with the WRJR rotation.
    T = hand.forward_kinematics(g.rotation.double(), g.translation.double(), g.joints.double())
    palm = T[:, hand.link_index("robot0:palm")]
    for i, e in enumerate(entries):
        q = e["qpos"]
        t_src = np.array([q["WRJTx"], q["WRJTy"], q["WRJTz"]])
        R_src = Rotation.from_euler("xyz", [q["WRJRx"], q["WRJRy"], q["WRJRz"]]).as_matrix()
        assert np.abs(palm[i, :3, 3].numpy() - t_src).max() < 1e-4
        assert np.abs(palm[i, :3, :3].numpy() - R_src).max() < 1e-5


def test_euler_matches_static_xyz():
    angles = torch.tensor([[0.3, -1.1, 2.0], [3.0, 0.5, -0.7]], dtype=torch.float64)
    ref = Rotation.from_euler("xyz", angles.numpy()).as_matrix()  # static axes: Rz Ry Rx
    assert np.abs(euler_sxyz_to_matrix(angles).numpy() - ref).max() < 1e-12


def test_scales_are_grouped_and_grasps_not_scaled(tmp_path, rng):
    e1, e2 = entry(rng, 0.06), entry(rng, 0.15)
    e2["qpos"] = dict(e1["qpos"])  # same hand pose on two mesh scales
    save_like_dexgraspnet(tmp_path / "obj.npy", [e1, e2, entry(rng, 0.06)])
    grasps = import_grasps("dexgraspnet", tmp_path / "obj.npy")
    assert sorted(grasps) == ["obj-scale0.0600", "obj-scale0.1500"]
    assert len(grasps["obj-scale0.0600"]) == 2 and len(grasps["obj-scale0.1500"]) == 1
    assert torch.equal(grasps["obj-scale0.0600"].translation[0], grasps["obj-scale0.1500"].translation[0])
    assert grasps["obj-scale0.1500"].object_id == "obj-scale0.1500"


def test_out_of_range_joints_clip_drop_error(tmp_path, rng):
    inside = entry(rng, 0.1)
    save_like_dexgraspnet(tmp_path / "o.npy", [entry(rng, 0.1, **{"robot0:FFJ1": 1.7}), inside])
    names = get_hand("shadow").joint_names
    clipped = import_grasps("dexgraspnet", tmp_path / "o.npy")["o-scale0.1000"]
    assert len(clipped) == 2
    assert abs(float(clipped.joints[0, names.index("robot0:FFJ1")]) - 1.571) < 1e-6
    expected = torch.tensor([float(inside["qpos"][n]) for n in names[2:]])
    assert torch.allclose(clipped.joints[1, 2:], expected)  # in-range grasps are untouched
    dropped = import_grasps("dexgraspnet", tmp_path / "o.npy", out_of_range="drop")["o-scale0.1000"]
    assert len(dropped) == 1
    with pytest.raises(InvalidInputError, match="robot0:FFJ1"):
        import_grasps("dexgraspnet", tmp_path / "o.npy", out_of_range="error")
    with pytest.raises(InvalidInputError, match="out_of_range"):
        import_grasps("dexgraspnet", tmp_path / "o.npy", out_of_range="wrap")


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_malicious_pickle_is_refused_and_never_runs(tmp_path, rng):
    marker = tmp_path / "pwned"
    bad = entry(rng, 0.1)
    bad["E_pen"] = _Evil(marker)
    save_like_dexgraspnet(tmp_path / "evil.npy", [bad])
    with pytest.raises(InvalidInputError, match=r"refused .*(posix|os)\.system"):
        import_grasps("dexgraspnet", tmp_path / "evil.npy")
    assert not marker.exists()


def test_builtins_outside_whitelist_refused(tmp_path):
    class Eval:
        def __reduce__(self):
            return eval, ("1+1",)

    array = np.empty(1, dtype=object)
    array[0] = {"qpos": Eval(), "scale": 0.1}
    np.save(tmp_path / "e.npy", array, allow_pickle=True)
    with pytest.raises(InvalidInputError, match=r"builtins\.eval"):
        load_npy(tmp_path / "e.npy")
    assert allowed_global("builtins", "dict") is dict and allowed_global("os", "system") is None


def test_numpy1_module_names_are_admitted(tmp_path, rng):
    """A NumPy-1 file names numpy.core.multiarray; protocol 3 as DexGraspNet writes it."""
    array = np.empty(2, dtype=object)
    array[:] = [entry(rng, 0.08), entry(rng, 0.08)]
    payload = pickle.dumps(array, protocol=3).replace(b"numpy._core.", b"numpy.core.")
    assert b"numpy.core.multiarray" in payload
    stream = io.BytesIO()
    npy_format.write_array_header_1_0(stream, npy_format.header_data_from_array_1_0(array))
    (tmp_path / "np1.npy").write_bytes(stream.getvalue() + payload)
    grasps = import_grasps("dexgraspnet", tmp_path / "np1.npy")
    assert len(grasps["np1-scale0.0800"]) == 2


@pytest.mark.parametrize("kind", ["garbage", "truncated", "float-array", "not-dicts", "no-qpos-key"])
def test_corrupt_files_raise_invalid_input(tmp_path, rng, kind):
    path = tmp_path / "bad.npy"
    if kind == "garbage":
        path.write_bytes(b"\x00\x01not a numpy file at all")
    elif kind == "truncated":
        save_like_dexgraspnet(path, [entry(rng, 0.1) for _ in range(3)])
        path.write_bytes(path.read_bytes()[:-200])
    elif kind == "float-array":
        np.save(path, np.zeros((3, 28)))
    elif kind == "not-dicts":
        save_like_dexgraspnet(path, ["a", "b"])
    else:
        e = entry(rng, 0.1)
        del e["qpos"]["robot0:THJ2"]
        save_like_dexgraspnet(path, [e])
    with pytest.raises(InvalidInputError):
        import_grasps("dexgraspnet", path)


def test_missing_path_and_empty_folder(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        import_grasps("dexgraspnet", tmp_path / "nope.npy")
    with pytest.raises(InvalidInputError, match="no .npy"):
        import_grasps("dexgraspnet", tmp_path)


HUGE = 400_000_000  # elements: 3.2 GB as an object array, from a file of a few hundred bytes


class _HugeByReconstruct:
    def __reduce__(self):
        return _MULTIARRAY_RECONSTRUCT, (np.ndarray, (HUGE,), np.dtype("O"))


class _HugeByState:
    def __reduce__(self):  # how np.save writes an object array, with a shape its list cannot fill
        return _MULTIARRAY_RECONSTRUCT, (np.ndarray, (0,), b"b"), (1, (HUGE,), np.dtype("O"), False, [None])


class _HugeByNdarrayCall:
    def __reduce__(self):
        return np.ndarray, ((HUGE,), np.dtype("O"))


_MULTIARRAY_RECONSTRUCT = np._core.multiarray._reconstruct

# Loads a file under an address-space limit of what the process holds now + 256 MB: allocating
# the file's declared arrays fails there (MemoryError), so only a refusal before allocating passes.
_LOAD_UNDER_LIMIT = """
import resource, sys
from equigrasp.data.importers.safe_pickle import load_npy
from equigrasp.errors import InvalidInputError
held = int(next(l for l in open("/proc/self/status") if l.startswith("VmSize")).split()[1]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (held + (256 << 20), resource.getrlimit(resource.RLIMIT_AS)[1]))
try:
    load_npy(sys.argv[1])
except InvalidInputError as exc:
    print(exc)
"""


def _hostile_npy(path, payload: bytes, descr: str = "|O") -> int:
    stream = io.BytesIO()
    npy_format.write_array_header_1_0(stream, {"descr": descr, "fortran_order": False, "shape": (1,)})
    path.write_bytes(stream.getvalue() + payload)
    return path.stat().st_size


@pytest.mark.parametrize("kind, refusal", [
    ("reconstruct", "declares shape"), ("state", "declares shape"), ("ndarray-call", "refused to call numpy.ndarray"),
    ("header", "declares shape")])
def test_tiny_file_declaring_huge_arrays_is_refused_before_allocating(tmp_path, kind, refusal):
    """Issue 23: a 339-byte file drove the importer to 3.4 GB before it was refused."""
    path = tmp_path / "huge.npy"
    if kind == "header":  # a plain float array whose header declares 3.2 GB and holds nothing
        stream = io.BytesIO()
        npy_format.write_array_header_1_0(stream, {"descr": "<f8", "fortran_order": False, "shape": (HUGE,)})
        path.write_bytes(stream.getvalue())
    else:
        obj = {"reconstruct": _HugeByReconstruct, "state": _HugeByState, "ndarray-call": _HugeByNdarrayCall}[kind]()
        _hostile_npy(path, pickle.dumps(obj, protocol=3))
    assert path.stat().st_size < 400
    done = subprocess.run([sys.executable, "-c", _LOAD_UNDER_LIMIT, str(path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert refusal in done.stdout and "MemoryError" not in done.stdout, done.stdout


class _SharedArgs:
    def __init__(self, args):
        self.args = args

    def __reduce__(self):  # the same args object each time: the pickle memoises it, ~7 bytes per array
        return _MULTIARRAY_RECONSTRUCT, self.args


def test_budget_covers_all_arrays_of_a_file_together(tmp_path):
    """Arrays that each fit the file's budget may not add up past it (2,000 x 48 KB from ~14 KB)."""
    args = (np.ndarray, (6000,), np.dtype("O"))
    size = _hostile_npy(tmp_path / "many.npy", pickle.dumps([_SharedArgs(args) for _ in range(2000)], protocol=3))
    assert 6000 * 8 < BYTES_PER_FILE_BYTE * size < 2000 * 6000 * 8
    with pytest.raises(InvalidInputError, match="declares shape"):
        load_npy(tmp_path / "many.npy")
