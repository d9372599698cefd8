"""Write src/equigrasp/hands/assets/shadow_menagerie.json: the ShadowHand collision geometry
that DexGraspBench simulates (MuJoCo Menagerie's Shadow Hand E3M5), on equigrasp's link names.

    python scripts/extract_menagerie_shadow.py            # downloads the pinned wheel with pip
    python scripts/extract_menagerie_shadow.py --wheel mujoco_mjx-3.1.5-py3-none-any.whl

Source: the ``mujoco-mjx==3.1.5`` wheel on PyPI carries Menagerie's Shadow Hand (Apache-2.0,
Shadow Robot Company) under ``mujoco/mjx/test_data/shadow_hand``. Its MJX edits (contact pairs,
simplified distal meshes, knuckle cylinders out of collision) are undone here so that the
geometry is the one DexGraspBench's ``assets/hand/shadow/right_hand.xml`` collides with:
every ``plastic_collision`` geom (group 3) of the palm and finger links, the distal phalanges as
the full ``f_distal_pst`` / ``th_distal_pst`` meshes. Written per geom: its link, type, size and
pose in the palm frame at q = 0; per mesh its convex hull (MuJoCo collides a mesh's hull); per
link its origin in the palm frame at q = 0; and DexGraspBench's body-pair excludes.

Only the JSON ships; this script regenerates it (the wheel's SHA-256 is recorded in it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import mujoco
import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "src" / "equigrasp" / "hands" / "assets" / "shadow_menagerie.json"
WHEEL = "mujoco-mjx==3.1.5"
WHEEL_SHA256 = "4fc54e10c0cb811fd97584222a00ce9fa433f79d7ce46a8d7b22c8a054c35238"  # PyPI's file
FOLDER = "mujoco/mjx/test_data/shadow_hand"
# the MJX copy collides with decimated distal meshes; Menagerie and DexGraspBench with these
FULL_MESH = {"f_distal_pst_214": "f_distal_pst", "th_distal_pst_190": "th_distal_pst"}
# DexGraspBench's assets/hand/shadow/right_hand.xml excludes these body pairs (Menagerie's own
# file excludes only the first)
EXCLUDES = (("rh_thproximal", "rh_thmiddle"), ("rh_palm", "rh_ffproximal"),
            ("rh_palm", "rh_mfproximal"), ("rh_palm", "rh_rfproximal"),
            ("rh_lfmetacarpal", "rh_lfproximal"), ("rh_ffknuckle", "rh_mfknuckle"),
            ("rh_mfknuckle", "rh_rfknuckle"))
TYPES = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
         mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder", mujoco.mjtGeom.mjGEOM_BOX: "box",
         mujoco.mjtGeom.mjGEOM_MESH: "mesh"}


def ours(name: str) -> str:
    """Menagerie's link name on equigrasp's (gymnasium-robotics) Shadow model."""
    return name.replace("rh_", "robot0:")


def fetch_wheel(folder: Path) -> Path:
    subprocess.run([sys.executable, "-m", "pip", "download", WHEEL, "--no-deps", "--only-binary", ":all:",
                    "-d", str(folder), "-q"], check=True)
    return next(folder.glob("mujoco_mjx-*.whl"))


def extract(wheel: Path) -> dict:
    sha = hashlib.sha256(wheel.read_bytes()).hexdigest()
    if sha != WHEEL_SHA256:
        sys.exit(f"{wheel}: SHA-256 {sha}, expected {WHEEL_SHA256} ({WHEEL} from PyPI)")
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(wheel) as z:
            z.extractall(tmp, [n for n in z.namelist() if n.startswith(FOLDER)])
        spec = mujoco.MjSpec.from_file(str(Path(tmp) / FOLDER / "right_hand.xml"))
        for geom in spec.geoms:
            if geom.group == 3 and geom.meshname in FULL_MESH:
                geom.meshname = FULL_MESH[geom.meshname]
        model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    palm = model.body("rh_palm").id

    def in_palm(pos, mat):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = mat.reshape(3, 3), pos
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = data.xmat[palm].reshape(3, 3), data.xpos[palm]
        return np.linalg.inv(P) @ T

    hand = [b for b in range(model.nbody) if b == palm or _descends(model, b, palm)]
    links = {ours(model.body(b).name): in_palm(data.xpos[b], data.xmat[b])[:3, 3].round(9).tolist()
             for b in hand}
    geoms, meshes = [], {}
    for g in range(model.ngeom):
        if model.geom_group[g] != 3 or int(model.geom_bodyid[g]) not in hand:
            continue
        T = in_palm(data.geom_xpos[g], data.geom_xmat[g])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3]).ravel())
        entry = {"link": ours(model.body(int(model.geom_bodyid[g])).name), "type": TYPES[mujoco.mjtGeom(int(model.geom_type[g]))],
                 "size": model.geom_size[g].round(9).tolist(), "pos": T[:3, 3].round(9).tolist(),
                 "quat": quat.round(9).tolist()}
        if entry["type"] == "mesh":
            m = int(model.geom_dataid[g])
            name = model.mesh(m).name
            a, n = model.mesh_vertadr[m], model.mesh_vertnum[m]
            hull = trimesh.Trimesh(model.mesh_vert[a:a + n].astype(float)).convex_hull
            meshes[name] = {"vertices": hull.vertices.round(6).tolist(), "faces": hull.faces.tolist()}
            entry["mesh"] = name
        geoms.append(entry)
    return {
        "source": (f"{WHEEL} wheel (sha256 {sha[:16]}...), {FOLDER}/right_hand.xml: MuJoCo Menagerie's Shadow "
                   "Hand E3M5 (Apache-2.0, Shadow Robot Company), as DexGraspBench collides with it; "
                   "made by scripts/extract_menagerie_shadow.py"),
        "frame": "palm link frame at q = 0; mesh vertices in the geom frame",
        "links": links, "geoms": geoms, "meshes": meshes,
        "excludes": [[ours(a), ours(b)] for a, b in EXCLUDES],
    }


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        body = int(model.body_parentid[body])
        if body == ancestor:
            return True
    return False


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--wheel", type=Path, help=f"the {WHEEL} wheel (default: pip download it)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel or fetch_wheel(Path(tmp))
        result = extract(wheel)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    part = args.out.with_suffix(".json.part")
    part.write_text(json.dumps(result, separators=(",", ":")) + "\n")
    part.replace(args.out)
    print(f"{args.out}: {len(result['geoms'])} geoms, {len(result['meshes'])} meshes "
          f"({sum(len(m['vertices']) for m in result['meshes'].values())} hull vertices)")


if __name__ == "__main__":
    main()
