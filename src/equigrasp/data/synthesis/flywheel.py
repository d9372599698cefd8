"""A flywheel start: initial grasps for an object from the passing grasps of solved objects.

Instead of DexGraspNet's palm-facing random start (:mod:`.init`), a flywheel build starts an
object's candidates from passing grasps of objects already in a dataset, moved onto it, and runs
a shorter schedule from there (``SynthesisConfig.first_step``). The sources are a dataset's
**training** objects only (:class:`GraspLibrary`), so no test object's grasps shape any data.

Moving grasps between objects (:func:`align_grasps`): each object has a principal frame
(:func:`principal_frame`: centroid ``c``, principal axes ``A`` (3, 3) as columns, right-handed,
signs fixed by the third moment, and the std along them, the extents ``e``). A source grasp
``(R, t)`` of an object with frame ``(c0, A0, e0)`` becomes, on the target ``(c, A, e)``::

    Q = A F A0^T          (F = diag(flip), a proper rotation when the flips multiply to 1)
    M(x) = c + A F S A0^T (x - c0),   S = diag(e / e0) with ``stretch``, else I
    R' = Q R,   t' = M(p) - Q (p - t)

with ``p`` the grasp's anchor (the mean of its stored contacts, else the root position): the
hand turns with the object's axes and moves so that its anchor lands where ``M`` takes it. Without
``stretch``, ``t' = c + Q (t - c0)`` for any ``p`` (bench/diagnose.py's retrieval row). The same
object at another scale (ids ``<base>@<scale>``, scaled about the object frame origin) needs no
principal axes: ``Q = I`` and ``M(x) = (s' / s) x`` (:func:`rescaled_frame`), exactly.

Which sources (:meth:`GraspLibrary.sources`): the training instances of the same base object
(nearest scale first) when the library has any, else the ``k`` training objects whose sorted
axis-aligned extents are nearest (log ratio, no mesh is loaded to rank), each under the four
proper sign choices of its principal axes. :meth:`GraspLibrary.starts` draws ``B`` starts from
the pool of moved grasps (each once before any twice) and jitters them
(``SynthesisConfig.start_*_jitter``: small, so that copies of one source grasp differ).
Every draw comes from the caller's ``torch.Generator``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.so3 import exp, require_generator
from equigrasp.grasp import Grasp

FLIPS = ((1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))  # proper sign choices
FRAME_POINTS = 4096  # surface samples per principal frame (fixed seed: a frame is a function of the mesh)
STRETCH_RANGE = (0.5, 2.0)  # per-axis extent ratios are clipped into this


@dataclass(frozen=True)
class PrincipalFrame:
    """centroid (3,), axes (3, 3) as columns (right-handed), extents (3,) std along each axis; float64."""

    centroid: np.ndarray
    axes: np.ndarray
    extents: np.ndarray


IDENTITY_FRAME = PrincipalFrame(np.zeros(3), np.eye(3), np.ones(3))


def principal_frame(points: np.ndarray) -> PrincipalFrame:
    """The principal frame of (N, 3) points: axes by decreasing variance, each axis' sign so the
    third moment along it is >= 0, the last flipped if needed to make the frame right-handed."""
    points = np.asarray(points, dtype=np.float64)
    require(points.ndim == 2 and points.shape[1] == 3 and len(points) >= 4, "points must be (N >= 4, 3)")
    c = points.mean(0)
    x = points - c
    values, axes = np.linalg.eigh(x.T @ x / len(x))
    axes = axes[:, ::-1].copy()
    for k in range(3):
        if np.mean((x @ axes[:, k]) ** 3) < 0:
            axes[:, k] *= -1
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return PrincipalFrame(c, axes, np.sqrt(np.maximum(values[::-1], 0)))


def surface_frame(obj) -> PrincipalFrame:
    """:func:`principal_frame` of ``FRAME_POINTS`` area-uniform surface samples of ``obj`` (seed 0)."""
    points, _ = obj.sample_surface(FRAME_POINTS, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    return principal_frame(points.numpy())


def rescaled_frame(frame: PrincipalFrame, factor: float) -> PrincipalFrame:
    """The frame of the same object scaled by ``factor`` about the object frame origin."""
    return PrincipalFrame(factor * frame.centroid, frame.axes, factor * frame.extents)


def align_grasps(source: Grasp, source_frame: PrincipalFrame, target_frame: PrincipalFrame,
                 flip=(1.0, 1.0, 1.0), *, stretch: bool = False) -> Grasp:
    """``source`` (grasps of the object of ``source_frame``) moved onto the object of
    ``target_frame`` (module docstring); float32, joints unchanged, no contacts or object id.

    Args:
        flip: (3,) signs applied to the target's axes (their product must be +1).
        stretch: scale by the extent ratios too (clipped into :data:`STRETCH_RANGE`), moving each
            grasp's anchor (its mean contact, else its root position) onto the stretched source.
    """
    flip = np.asarray(flip, dtype=np.float64)
    require(flip.shape == (3,) and np.all(np.abs(flip) == 1) and np.prod(flip) == 1,
            f"flip must be three signs whose product is +1, got {flip.tolist()}")
    target_axes = target_frame.axes * flip
    Q = torch.from_numpy(target_axes @ source_frame.axes.T)
    R = source.rotation.double()
    t = source.translation.double()
    c0, c = torch.from_numpy(source_frame.centroid), torch.from_numpy(target_frame.centroid)
    if stretch:
        ratio = np.clip(target_frame.extents / np.maximum(source_frame.extents, 1e-9), *STRETCH_RANGE)
        M = torch.from_numpy(target_axes @ np.diag(ratio) @ source_frame.axes.T)
        anchor = source.contacts.double().mean(1) if source.contacts is not None else t
        t = c + (anchor - c0) @ M.T - (anchor - t) @ Q.T
    else:
        t = c + (t - c0) @ Q.T
    return Grasp(source.hand, (Q @ R).float(), t.float(), source.joints.float(), source.joint_names)


def cycled_permutation(n: int, count: int, generator: torch.Generator) -> torch.Tensor:
    """(count,) indices into ``range(n)``: random permutations of it, one after another, so no
    index comes k + 1 times before every index came k times."""
    rounds = -(-count // n)
    return torch.cat([torch.randperm(n, generator=generator) for _ in range(rounds)])[:count]


def jittered(grasp: Grasp, hand, rotation: float, translation: float, joints: float,
             generator: torch.Generator) -> Grasp:
    """``grasp`` with Gaussian noise: a rotation vector of std ``rotation`` (rad) per axis applied
    in the object frame, ``translation`` (m) per axis, ``joints`` times each joint's range; joints
    clipped into the limits. float64."""
    require_generator(generator, "jittered")
    b = len(grasp)
    turn = exp(rotation * torch.randn(b, 3, generator=generator, dtype=torch.float64))
    shift = translation * torch.randn(b, 3, generator=generator, dtype=torch.float64)
    limits = hand.joint_limits.double()
    span = limits[:, 1] - limits[:, 0]
    q = grasp.joints.double() + joints * span * torch.randn(b, hand.dof, generator=generator, dtype=torch.float64)
    q = torch.minimum(torch.maximum(q, limits[:, 0]), limits[:, 1])
    return Grasp(grasp.hand, turn @ grasp.rotation.double(), grasp.translation.double() + shift, q, grasp.joint_names)


class GraspLibrary:
    """Passing grasps of a dataset's training objects, as flywheel starts for other objects.

    Args:
        root: a dataset folder made by ``equigrasp synth`` (``splits.json`` and shards).
        neighbours: how many nearest training objects a new object draws from (3).

    Only objects of ``splits.json``'s ``train`` split with at least one passing grasp are used.
    Shards and frames are read once per library (lazily).
    """

    def __init__(self, root: str | os.PathLike, neighbours: int = 3):
        from equigrasp.data.dataset import load_splits
        from equigrasp.data.shards import load_index

        root = Path(root)
        if not (root / "splits.json").is_file() or not (root / "index.json").is_file():
            raise InvalidInputError(f"flywheel source {root}: not a dataset folder (no splits.json or index.json); "
                                    "give one made by `equigrasp synth`, e.g. datasets/shadow-v1")
        require_int(neighbours, "neighbours")
        index = load_index(root)
        self.root, self.neighbours = root, neighbours
        self.hand = index.get("info", {}).get("hand")
        entries = index["objects"]
        self.ids = sorted(i for i in load_splits(root).get("train", ()) if entries.get(i, {}).get("passed", 0) > 0)
        if not self.ids:
            raise InvalidInputError(f"flywheel source {root} has no training object with a passing grasp")
        self._grasps: dict[str, Grasp] = {}
        self._frames: dict[str, PrincipalFrame] = {}

    def passing(self, object_id: str) -> Grasp:
        """The passing grasps of a library object (shard order)."""
        from equigrasp.data.shards import read_shard, shard_path

        if object_id not in self._grasps:
            shard = read_shard(shard_path(self.root, object_id), validate=False)
            self._grasps[object_id] = shard.grasp[np.flatnonzero(shard.success).tolist()]
        return self._grasps[object_id]

    def frame(self, object_id: str) -> PrincipalFrame:
        """The surface principal frame of a built-in object (cached)."""
        from equigrasp.objects import load_object

        if object_id not in self._frames:
            self._frames[object_id] = surface_frame(load_object(object_id))
        return self._frames[object_id]

    def sources(self, object_id: str) -> tuple[str, list[str]]:
        """``("scale", ids)``: the library's instances of the object's base (nearest scale first),
        or ``("nearest", ids)``: the ``neighbours`` library objects of nearest sorted extents."""
        from equigrasp.objects.sets import object_extents, split_scale

        base, scale = split_scale(object_id)
        same = [i for i in self.ids if split_scale(i)[0] == base]
        if same:
            return "scale", sorted(same, key=lambda i: (abs(math.log(split_scale(i)[1] / scale)), i))
        extents = np.sort(object_extents(object_id))
        distance = {i: float(np.abs(np.log(np.sort(object_extents(i)) / extents)).sum()) for i in self.ids}
        return "nearest", sorted(self.ids, key=lambda i: (distance[i], i))[:self.neighbours]

    def pool(self, object_id: str, obj) -> tuple[Grasp, dict]:
        """Every source grasp moved onto ``obj`` (the object ``object_id``), and where they came
        from (``{"rule": "scale" | "nearest", "sources": ids}``)."""
        from equigrasp.objects.sets import split_scale

        rule, ids = self.sources(object_id)
        if rule == "scale":  # the same shape: exact, no principal axes
            source = ids[0]
            factor = split_scale(object_id)[1] / split_scale(source)[1]
            moved = [align_grasps(self.passing(source), IDENTITY_FRAME, rescaled_frame(IDENTITY_FRAME, factor),
                                  stretch=True)]  # M(x) = factor x, Q = I
            ids = ids[:1]
        else:
            target = surface_frame(obj)
            moved = [align_grasps(self.passing(i), self.frame(i), target, flip, stretch=True)
                     for i in ids for flip in FLIPS]
        return Grasp.cat(moved), {"rule": rule, "sources": ids}

    def starts(self, object_id: str, obj, hand, config, generator: torch.Generator,
               pool: Grasp | None = None) -> Grasp:
        """``config.batch_size`` starts for ``obj``: grasps of :meth:`pool` (or the given one) in a
        random order, each once before any twice (:func:`cycled_permutation`), jittered by
        ``config.start_*_jitter``; float64, object id set."""
        require_generator(generator, "GraspLibrary.starts")
        if self.hand is not None and self.hand != hand.name:
            raise InvalidInputError(f"flywheel source {self.root} holds {self.hand!r} grasps, not {hand.name!r}")
        pool = self.pool(object_id, obj)[0] if pool is None else pool
        pick = cycled_permutation(len(pool), config.batch_size, generator)
        drawn = jittered(pool[pick], hand, config.start_rotation_jitter, config.start_translation_jitter,
                         config.start_joint_jitter, generator)
        return Grasp(drawn.hand, drawn.rotation, drawn.translation, drawn.joints, drawn.joint_names,
                     object_id=object_id)
