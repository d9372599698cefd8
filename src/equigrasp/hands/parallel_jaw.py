"""Parallel-jaw geometry read from a hand's collision primitives: closing axis, pad centre and
extent, opening, and the joint <-> finger-gap map (:func:`pad_geometry`).

Used by the antipodal sampler (:mod:`equigrasp.data.synthesis.antipodal`) to place the fingers
and by the lift-and-shake test (:mod:`equigrasp.sim.lift`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from equigrasp.errors import InvalidInputError

PARALLEL_JAW_HANDS = ("panda",)
_PAD_TOLERANCE = 5e-4  # m: primitives whose inner face lies this close to a finger's innermost form its pad


@dataclass(frozen=True)
class PadGeometry:
    """The finger pads of a parallel-jaw hand, in its root frame.

    Attributes:
        closing_axis: (3,) unit vector from the first fingertip's pad toward the second's (the
            direction the first finger moves when closing).
        approach: (3,) the hand's unit approach direction (orthogonal to ``closing_axis``).
        binormal: (3,) ``closing_axis x approach``.
        centre: (3,) midway between the pad faces and in the middle of their common extent along
            ``approach`` and ``binormal``; the same at every opening (the fingers move symmetrically).
        half_length: half the pads' common extent along ``approach`` (m).
        half_width: half their common extent along ``binormal`` (m).
        open_gap, closed_gap: distance between the pad faces at the open pose and at the lower
            joint limits (m).
        open_joints, closed_joints: (K,) those two poses.
    """

    closing_axis: np.ndarray
    approach: np.ndarray
    binormal: np.ndarray
    centre: np.ndarray
    half_length: float
    half_width: float
    open_gap: float
    closed_gap: float
    open_joints: np.ndarray
    closed_joints: np.ndarray

    @property
    def basis(self) -> np.ndarray:
        """(3, 3) columns ``closing_axis, approach, binormal`` (a right-handed frame)."""
        return np.stack([self.closing_axis, self.approach, self.binormal], axis=1)

    def joints_for_gap(self, gap) -> np.ndarray:
        """(..., K) joints whose pad faces are ``gap`` (...) apart (m); prismatic fingers: linear."""
        s = (np.asarray(gap, np.float64)[..., None] - self.closed_gap) / (self.open_gap - self.closed_gap)
        return self.closed_joints + s * (self.open_joints - self.closed_joints)

    def gap_for_joints(self, joints) -> np.ndarray:
        """(...) pad-face gap (m) of joints (..., K), the inverse of :meth:`joints_for_gap`."""
        s = (np.asarray(joints, np.float64) - self.closed_joints) / (self.open_joints - self.closed_joints)
        return self.closed_gap + s.mean(axis=-1) * (self.open_gap - self.closed_gap)


def pad_geometry(hand) -> PadGeometry:
    """Read the pads of a parallel-jaw hand from its collision boxes and fingertip frames.

    The closing axis joins the two fingertip frames. A finger's pad is the set of its box
    primitives whose inner face (support along the closing direction) lies within 0.5 mm of the
    finger's innermost one (Panda: the four small pad boxes, whose faces sit at the joint value
    from the centre plane). Raises InvalidInputError for a hand that is not a parallel-jaw hand.
    """
    require_parallel_jaw(hand)
    q_open = hand.canonical_open_pose().double()
    q_closed = hand.joint_limits[:, 0].double()
    u, a, faces_open, extent = _pad_faces(hand, q_open)
    _, _, faces_closed, _ = _pad_faces(hand, q_closed, u)
    b = np.cross(u, a)
    lo, hi = extent[:, 0], extent[:, 1]
    if not np.all(hi > lo):
        raise InvalidInputError(f"the pads of hand {hand.name!r} do not face each other")
    middle = 0.5 * (lo + hi)
    centre = u * 0.5 * (faces_open[0] + faces_open[1]) + a * middle[0] + b * middle[1]
    return PadGeometry(closing_axis=u, approach=a, binormal=b, centre=centre,
                       half_length=float(0.5 * (hi[0] - lo[0])), half_width=float(0.5 * (hi[1] - lo[1])),
                       open_gap=float(faces_open[1] - faces_open[0]),
                       closed_gap=float(faces_closed[1] - faces_closed[0]),
                       open_joints=q_open.numpy(), closed_joints=q_closed.numpy())


def require_parallel_jaw(hand) -> None:
    """Raise InvalidInputError unless ``hand`` is a registered parallel-jaw hand."""
    if getattr(hand, "name", None) not in PARALLEL_JAW_HANDS:
        raise InvalidInputError(
            f"hand {getattr(hand, 'name', hand)!r} is not a parallel-jaw gripper; antipodal synthesis and the "
            f"lift test support {', '.join(PARALLEL_JAW_HANDS)} (get_hand('panda')); for dexterous hands use "
            "equigrasp.data.synthesis.synthesise and equigrasp.sim.judge_grasps")


def _pad_faces(hand, joints: torch.Tensor, u: np.ndarray | None = None):
    """Closing axis u (from the fingertip frames unless given), approach a (root frame), the
    pad-face coordinates along u (2,) of the two fingers at ``joints`` (K,), and their common
    (approach, binormal) extent (2, 2) as [lo, hi] rows."""
    pose = hand.pose(torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64), joints[None])
    if u is None:
        tips = pose.fingertip_frames()[0, :, :3, 3].numpy()
        u = (tips[1] - tips[0]) / np.linalg.norm(tips[1] - tips[0])
    a = hand.approach_direction.double().numpy()
    if abs(u @ a) > 1e-6:
        raise InvalidInputError(f"hand {hand.name!r}: the fingertips do not close across the approach direction")
    b = np.cross(u, a)
    T = pose.primitive_poses()[0].numpy()
    faces, extent = [], np.array([[-np.inf, np.inf], [-np.inf, np.inf]])
    for f, inward in enumerate((u, -u)):
        link = hand.link_index(hand.spec.fingertips[f].link)
        boxes = [k for k, p in enumerate(hand.primitives) if p.link == link and p.kind == "box"]
        if not boxes:
            raise InvalidInputError(f"hand {hand.name!r}: fingertip link has no box primitives for a pad")
        size = np.stack([hand.primitives[k].size for k in boxes])  # (P, 3) half extents
        R, c = T[boxes, :3, :3], T[boxes, :3, 3]
        inner = c @ inward + _support(R, size, inward)
        pad = inner >= inner.max() - _PAD_TOLERANCE
        faces.append(float(inner.max() * (1.0 if f == 0 else -1.0)))
        for row, d in enumerate((a, b)):
            centre, half = c[pad] @ d, _support(R, size, d)[pad]
            extent[row] = [max(extent[row, 0], (centre - half).min()), min(extent[row, 1], (centre + half).max())]
    return u, a, np.array(faces), extent


def _support(R: np.ndarray, size: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(P,) half extent along unit ``d`` of boxes with axes R (P, 3, 3) and half sizes (P, 3)."""
    return (np.abs(np.einsum("pji,j->pi", R, d)) * size).sum(-1)
