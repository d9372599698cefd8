"""Load a hand from an MJCF file and build its differentiable kinematic chain.

The hand is kept alone in its :class:`mujoco.MjSpec`: the root body stays a child of the
world, moved to the identity pose, and everything else in the world body (floors, targets,
lights) is deleted. Kinematics come from the compiled model, so FK agrees with MuJoCo by
construction of the chain (checked against ``mj_kinematics`` in the tests).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from equigrasp.errors import InvalidInputError

_JOINT_TYPES = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}


def load_mjcf_hand(path: Path, root_body: str) -> mujoco.MjSpec:
    """A fresh spec holding only the subtree of ``root_body``, that body at the world origin.

    Args:
        path: MJCF file; its includes are resolved relative to its folder.
        root_body: a direct child of the world body.
    """
    spec = mujoco.MjSpec.from_file(str(path))
    _make_asset_dirs_absolute(spec, path.parent)
    keep_hand_only(spec, root_body)
    return spec


def _make_asset_dirs_absolute(spec: mujoco.MjSpec, folder: Path) -> None:
    """Absolute mesh/texture folders, so the spec compiles wherever it is later written."""
    for attr in ("meshdir", "texturedir"):
        setattr(spec, attr, str((folder / (getattr(spec, attr) or "")).resolve()))


def keep_hand_only(spec: mujoco.MjSpec, root_body: str) -> None:
    """Delete everything in the world body except ``root_body``; put that body at the origin."""
    root = spec.body(root_body)
    if root is None or root.parent.name != spec.worldbody.name:
        raise InvalidInputError(f"hand root body {root_body!r} must be a direct child of the world")
    world = spec.worldbody
    others = [b for b in world.bodies if b.name != root_body]
    for element in [*others, *world.geoms, *world.sites, *world.lights, *world.cameras]:
        spec.delete(element)
    root.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
    root.pos = [0.0, 0.0, 0.0]
    root.quat = [1.0, 0.0, 0.0, 0.0]


def subtree_bodies(model: mujoco.MjModel, root_body: str) -> list[int]:
    """Body ids of ``root_body`` and its descendants, in MuJoCo's (depth-first) id order."""
    root = model.body(root_body).id
    ids = []
    for body in range(model.nbody):
        b = body
        while b not in (0, root):
            b = int(model.body_parentid[b])
        if b == root:
            ids.append(body)
    return ids


def kinematic_xml(model: mujoco.MjModel, root_body: str) -> str:
    """MJCF text of bodies and joints only (no geoms, no assets), root at the identity.

    Pose numbers are the compiled model's, so defaults, euler angles and URDF conversion are
    already applied. Every body gets a unit inertial so the text compiles on its own.
    """
    bodies = subtree_bodies(model, root_body)
    children: dict[int, list[int]] = {b: [] for b in bodies}
    for b in bodies[1:]:
        children[int(model.body_parentid[b])].append(b)

    def body_xml(b: int, depth: int) -> list[str]:
        pad = "  " * depth
        pos, quat = (np.zeros(3), np.array([1.0, 0, 0, 0])) if depth == 1 else (
            model.body_pos[b], model.body_quat[b])
        lines = [f'{pad}<body name="{model.body(b).name}" pos="{_vec(pos)}" quat="{_vec(quat)}">',
                 f'{pad}  <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>']
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            lines.append(pad + "  " + _joint_xml(model, j))
        for c in children[b]:
            lines += body_xml(c, depth + 1)
        return [*lines, f"{pad}</body>"]

    body = "\n".join(body_xml(bodies[0], 1))
    return f'<mujoco>\n<compiler angle="radian"/>\n<worldbody>\n{body}\n</worldbody>\n</mujoco>\n'


def _joint_xml(model: mujoco.MjModel, j: int) -> str:
    kind = _JOINT_TYPES.get(int(model.jnt_type[j]))
    name = model.joint(j).name
    if kind is None:
        raise InvalidInputError(f"joint {name!r}: only hinge and slide joints are supported in a hand")
    if np.abs(model.jnt_pos[j]).max() > 0:
        raise InvalidInputError(f"joint {name!r}: joints must sit at their body's origin")
    lo, hi = model.jnt_range[j]
    return (f'<joint name="{name}" type="{kind}" axis="{_vec(model.jnt_axis[j])}" '
            f'limited="true" range="{float(lo)!r} {float(hi)!r}"/>')


def _vec(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)


def patch_pytorch_kinematics() -> None:
    """Let pytorch_kinematics 0.10 read joint types of mujoco >= 3.17 (numpy int keys).

    Its MJCF loader looks joint types up with ``np.int32`` values in a dict keyed by
    ``mjtJoint`` members; re-keying it by plain ``int`` makes the lookup work. Idempotent.
    """
    from pytorch_kinematics import mjcf as pk_mjcf

    # mjtJoint members compare equal to ints but not to np.int32, so rekey by plain int.
    pk_mjcf.JOINT_TYPE_MAP = {int(key): value for key, value in pk_mjcf.JOINT_TYPE_MAP.items()}


def build_chain(model: mujoco.MjModel, root_body: str, dtype):
    """pytorch_kinematics chain of the hand rooted at ``root_body`` (identity root pose)."""
    import pytorch_kinematics as pk

    patch_pytorch_kinematics()
    chain = pk.build_chain_from_mjcf(kinematic_xml(model, root_body), body=root_body)
    return chain.to(dtype=dtype)
