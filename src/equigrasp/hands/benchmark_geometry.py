"""A hand's collision geometry as DexGraspBench simulates it, for the ``dexgraspbench`` preset.

equigrasp's judge and synthesis collide with the hand's fitted primitives
(:attr:`HandModel.primitives <equigrasp.hands.model.HandModel.primitives>`). DexGraspBench
collides with its own hand model, and the two surfaces differ by millimetres (docs/evaluation.md,
"Hand geometry"), which is most of the gap between the two judges' verdicts. A hand may therefore
declare a *benchmark geometry* (:attr:`HandSpec.benchmark_geometry
<equigrasp.hands.spec.HandSpec.benchmark_geometry>`, a file in ``equigrasp/hands/assets``); a
shake-test config with ``hand_geometry="benchmark"`` then swaps it in
(:func:`apply_benchmark_geometry`):

* the hand's primitives leave collision (they stay in the model, ``contype = conaffinity = 0``);
* every link the file places is moved so that its origin sits where the benchmark's hand has it
  at q = 0, in the palm frame (Shadow: the little finger's metacarpal and knuckle, 28 and 1.8 mm,
  and the thumb base, 0.4 mm); orientations and joint axes stay the hand's own;
* the file's geoms are added on their links at their palm-frame poses at q = 0 (boxes,
  capsules, cylinders, spheres, and convex-hull meshes), group 3, colliding;
* self-collision follows the benchmark: every pair of links collides except parent-child pairs
  (MuJoCo's rule) and the file's excludes.

Contact parameters (friction, condim, solref, solimp) are the config's, written by the scene
builder as for any hand geom. Body masses and inertias stay the hand's (frozen by
:func:`~equigrasp.hands.sim.simulation_spec`).

The Shadow file, ``shadow_menagerie.json``, is made by ``scripts/extract_menagerie_shadow.py``
from the ``mujoco-mjx==3.1.5`` wheel (MuJoCo Menagerie's Shadow Hand E3M5, Apache-2.0).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.hands.collision import GEOM_TYPE

ASSETS = Path(__file__).parent / "assets"
# a link closer than this to the benchmark's position is left where it is
_PLACEMENT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class BenchmarkGeom:
    """One collision geom: ``link``, ``kind`` (a key of GEOM_TYPE), MuJoCo ``size``, palm-frame
    pose at q = 0 (``pos``, wxyz ``quat``), and for meshes the ``mesh`` name."""

    link: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    mesh: str | None = None


@dataclass(frozen=True)
class BenchmarkGeometry:
    """A benchmark's collision geometry of a hand (see the module notes)."""

    source: str
    links: dict[str, tuple[float, float, float]]
    geoms: tuple[BenchmarkGeom, ...]
    meshes: dict[str, tuple[np.ndarray, np.ndarray]]
    excludes: tuple[tuple[str, str], ...]


@lru_cache(maxsize=None)
def load_benchmark_geometry(name: str) -> BenchmarkGeometry:
    """Read ``equigrasp/hands/assets/<name>`` (a JSON file written by an extraction script)."""
    path = ASSETS / name
    if not path.is_file():
        raise InvalidInputError(f"no benchmark geometry {name!r} in {ASSETS}")
    raw = json.loads(path.read_text())
    geoms = []
    for g in raw["geoms"]:
        kind = g["type"]
        if kind not in GEOM_TYPE and kind != "mesh":
            raise InvalidInputError(f"{path}: geom type {g['type']!r} is not one equigrasp builds")
        if kind == "mesh" and g.get("mesh") not in raw["meshes"]:
            raise InvalidInputError(f"{path}: geom on {g['link']} names a missing mesh {g.get('mesh')!r}")
        geoms.append(BenchmarkGeom(g["link"], kind, tuple(g["size"]), tuple(g["pos"]), tuple(g["quat"]),
                                   g.get("mesh")))
    meshes = {k: (np.asarray(m["vertices"], np.float64), np.asarray(m["faces"], np.int32))
              for k, m in raw["meshes"].items()}
    return BenchmarkGeometry(raw["source"], {k: tuple(v) for k, v in raw["links"].items()}, tuple(geoms),
                             meshes, tuple(tuple(e) for e in raw["excludes"]))


def geom_name(k: int) -> str:
    """Name of the simulation geom of the benchmark geometry's geom ``k``."""
    return f"benchmark_collision_{k}"


def apply_benchmark_geometry(spec: mujoco.MjSpec, hand, geometry: BenchmarkGeometry) -> None:
    """Swap ``hand``'s primitives in ``spec`` (from :func:`~equigrasp.hands.sim.simulation_spec`)
    for ``geometry`` (see the module notes)."""
    missing = sorted({g.link for g in geometry.geoms} - set(hand.link_names))
    if missing:
        raise InvalidInputError(f"benchmark geometry ({geometry.source[:40]}...) names links "
                                f"{missing} that hand {hand.name!r} does not have")
    origins, rotations = _palm_frames(hand)
    _place_links(spec, hand, geometry, origins, rotations)
    for body_spec in spec.bodies:
        for geom in body_spec.geoms:
            if geom.name.startswith("hand_collision_"):
                geom.contype = geom.conaffinity = 0
    for element in list(spec.excludes):
        spec.delete(element)
    for name, (vertices, faces) in geometry.meshes.items():
        mesh = spec.add_mesh(name=f"benchmark_mesh_{name}")
        mesh.uservert = vertices.astype(np.float32).ravel()
        mesh.userface = faces.ravel()
    for k, g in enumerate(geometry.geoms):
        R_link, p_link = rotations[g.link], origins[g.link]
        R_geom = np.zeros(9)
        mujoco.mju_quat2Mat(R_geom, np.asarray(g.quat, float))
        local = R_link.T @ R_geom.reshape(3, 3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(local).ravel())
        extra = {"meshname": f"benchmark_mesh_{g.mesh}"} if g.mesh else {}
        spec.body(g.link).add_geom(
            name=geom_name(k), type=mujoco.mjtGeom.mjGEOM_MESH if g.mesh else GEOM_TYPE[g.kind],
            size=np.asarray(g.size, float), pos=R_link.T @ (np.asarray(g.pos) - p_link), quat=quat,
            contype=1, conaffinity=1, margin=0.0, gap=0.0, group=3, **extra)
    for a, b in geometry.excludes:
        spec.add_exclude(bodyname1=a, bodyname2=b)


def _palm_frames(hand) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Every link's origin and rotation in the palm frame at the model's q = 0."""
    model = hand.mj_model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    palm = model.body(hand.spec.palm_link).id
    Rp, tp = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    origins, rotations = {}, {}
    for b in range(1, model.nbody):
        name = model.body(b).name
        origins[name] = Rp.T @ (data.xpos[b] - tp)
        rotations[name] = Rp.T @ data.xmat[b].reshape(3, 3)
    return origins, rotations


def _place_links(spec, hand, geometry, origins, rotations) -> None:
    """Move each placed link's origin to the benchmark's (parents first); update ``origins`` to
    the moved positions of every link below a moved one."""
    model = hand.mj_model
    for b in range(1, model.nbody):  # MuJoCo numbers bodies parents first
        name = model.body(b).name
        parent = model.body(int(model.body_parentid[b])).name
        if parent not in origins:
            continue
        if name in geometry.links:
            target = np.asarray(geometry.links[name], float)
        else:  # follows its parent: same local offset
            target = origins[parent] + rotations[parent] @ model.body_pos[b]
        if np.linalg.norm(target - origins[name]) > _PLACEMENT_TOLERANCE:
            spec.body(name).pos = rotations[parent].T @ (target - origins[parent])
            origins[name] = target
