"""Antipodal grasp sampling for the parallel-jaw Panda hand, and labelled shards (ACRONYM-style).

:func:`antipodal_candidates` samples grasps geometrically:

1. surface points p1 with outward normals n1 (area-uniform);
2. a ray from p1 into the object along -n1 (or, with ``ray_spread > 0``, a direction drawn
   uniformly in that fraction of the friction cone about -n1); its first exit is p2, with the
   exit face's outward normal n2;
3. the pair is antipodal if the axis p1 -> p2 lies in both friction cones, angle(p2 - p1, -n1)
   and angle(p1 - p2, -n2) below atan(mu), and fits if ``min_width <= |p2 - p1|`` and
   ``|p2 - p1| + width_margin <= open gap`` (the pad-face gap of the open hand, 0.08 m);
4. the hand is placed with its closing axis along p1 -> p2 (first finger on p1), its approach at
   ``approach_samples`` angles about that axis (evenly spaced from a random phase per pair),
   and the pair's midpoint on the pad centre moved by a depth drawn from ``depth_range`` toward
   the palm (pad geometry from the hand's collision primitives: :func:`~equigrasp.hands.parallel_jaw.pad_geometry`);
5. open-pose collision check: the penetration is the larger of the deepest object surface
   sample inside the hand primitives (hand SDF) and the deepest hand-primitive surface sample
   inside the object (object SDF); candidates deeper than ``max_penetration`` are dropped.

Grasps carry ``joints`` = the pads at the pair's width (touching p1 and p2), ``pregrasp_joints``
= open, ``squeeze_joints`` = closed (the fingers are driven shut and stall on the object), and
``contacts`` / ``normals`` (B, 2, 3) = (p1, p2) / (n1, n2).

:func:`panda_shard` labels them with the gravity-on lift-and-shake test
(:mod:`equigrasp.sim.lift`) and records the shared judge's verdict next to it; positives and
negatives are both kept, as ACRONYM does.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import igl
import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError, require_int
from equigrasp.geometry.so3 import require_generator
from equigrasp.grasp import Grasp
from equigrasp.hands.collision import primitive_mesh
from equigrasp.hands.parallel_jaw import PadGeometry, pad_geometry, require_parallel_jaw
from equigrasp.sim.lift import LiftConfig, lift_and_shake

_CHUNK, _MIN_CHUNK = 256, 16  # surface samples per round: about twice the pairs still needed, within these
_RAY_START = 1e-6  # m: hits closer than this to p1 are p1's own face
_DEFAULT_LIFT = LiftConfig()


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of antipodal sampling (SI units: m, rad).

    Attributes:
        num_candidates: grasps returned at most per object (sampling stops once found).
        friction: friction coefficient mu of the cone test; half-angle atan(mu) (0.5: 26.6 deg,
            below the judge's 0.6, so sampled pairs keep a margin).
        approach_samples: approach directions per pair, rotations about the pair axis.
        depth_range: (lo, hi) depth of the pair's midpoint from the pad centre along the
            approach, positive toward the palm, drawn uniformly; must stay within the pads
            (Panda: +-8.5 mm).
        width_margin: the open gap must exceed the pair's width by this (m).
        min_width: narrower pairs are dropped (m).
        max_pairs: surface samples (ray origins) drawn at most.
        ray_spread: fraction of the friction cone the ray direction is drawn in about -n1
            (0: exactly -n1).
        max_penetration: open-pose hand-object penetration allowed (m).
        object_points: object surface samples for the hand-SDF check (the mesh's vertices are
            added when there are at most this many).
        edge_spacing: spacing of the samples along the object's sharp edges for that check (m).
        hand_spacing: about one hand-primitive sample per ``hand_spacing``^2 for the object-SDF
            check (m).
    """

    num_candidates: int = 128
    friction: float = 0.5
    approach_samples: int = 4
    depth_range: tuple[float, float] = (-0.004, 0.004)
    width_margin: float = 0.005
    min_width: float = 0.002
    max_pairs: int = 2048
    ray_spread: float = 0.0
    max_penetration: float = 0.001
    object_points: int = 1024
    edge_spacing: float = 0.002
    hand_spacing: float = 0.003

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth_range", tuple(float(d) for d in self.depth_range))
        for name in ("num_candidates", "approach_samples", "max_pairs", "object_points"):
            require_int(getattr(self, name), f"AntipodalConfig.{name}")
        if not (math.isfinite(self.friction) and self.friction > 0):
            raise InvalidInputError(f"AntipodalConfig.friction={self.friction!r} must be > 0 (e.g. 0.5)")
        for name in ("width_margin", "min_width", "max_penetration"):
            if not getattr(self, name) >= 0:
                raise InvalidInputError(f"AntipodalConfig.{name}={getattr(self, name)!r} must be >= 0 (metres)")
        for name in ("edge_spacing", "hand_spacing"):
            if not getattr(self, name) >= 5e-4:
                raise InvalidInputError(f"AntipodalConfig.{name}={getattr(self, name)!r} must be >= 0.0005 (metres)")
        if not 0.0 <= self.ray_spread <= 1.0:
            raise InvalidInputError(f"AntipodalConfig.ray_spread={self.ray_spread!r} must lie in [0, 1]")
        if len(self.depth_range) != 2 or not self.depth_range[0] <= self.depth_range[1]:
            raise InvalidInputError(f"AntipodalConfig.depth_range={self.depth_range!r} must be (lo, hi) with lo <= hi")

    @property
    def cone_angle(self) -> float:
        """Friction-cone half-angle atan(mu) (rad)."""
        return math.atan(self.friction)

    def replace(self, **changes) -> AntipodalConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def antipodal_candidates(hand, obj, config: AntipodalConfig = AntipodalConfig(), *,
                         generator: torch.Generator) -> tuple[Grasp, dict]:
    """Sample collision-free antipodal grasps of the Panda ``hand`` on ``obj`` (module notes).

    Args:
        hand: the Panda HandModel. obj: an ObjectModel or built-in object id.
        config: sampling settings.
        generator: torch generator for every draw (same state, same grasps).

    Returns:
        grasps: B <= ``num_candidates`` grasps (object frame, float32, ``object_id = obj.name``);
            B = 0 when nothing survives (``info["reason"]`` says why).
        info: per-candidate tensors ``width`` (B,), ``cone_angles`` (B, 2) rad at p1 and p2,
            ``penetration`` (B,) m, ``depth`` (B,) m, ``approach_angle`` (B,) rad; counts
            ``samples``, ``ray_hits``, ``antipodal``, ``fitting``, ``placed``,
            ``collision_free``; ``reason`` ("" when B > 0) and ``seconds``.
    """
    require_parallel_jaw(hand)
    require_generator(generator, "antipodal_candidates")
    if isinstance(obj, str):
        from equigrasp.objects import load_object

        obj = load_object(obj)
    pads = pad_geometry(hand)
    _check_depth(config, pads)
    started = time.perf_counter()
    object_points = _object_points(obj, config, generator)
    hand_points = _hand_points(hand, config.hand_spacing)
    counts = dict.fromkeys(("samples", "ray_hits", "antipodal", "fitting", "placed", "collision_free"), 0)
    narrowest, found = math.inf, []
    while counts["samples"] < config.max_pairs and counts["collision_free"] < config.num_candidates:
        wanted = 2 * (config.num_candidates - counts["collision_free"]) // config.approach_samples
        n = min(_CHUNK, config.max_pairs - counts["samples"], max(_MIN_CHUNK, wanted))
        pairs = _antipodal_pairs(obj, n, config, pads.open_gap, generator, counts)
        if pairs["width"].numel():
            narrowest = min(narrowest, float(pairs["width"].min()))
        fits = pairs.pop("fits")
        pairs = {k: v[fits] for k, v in pairs.items()}
        counts["fitting"] += len(pairs["width"])
        if not len(pairs["width"]):
            continue
        placed = _place(pads, pairs, config, generator)
        counts["placed"] += len(placed["width"])
        placed["penetration"] = _penetration(hand, obj, pads, placed, object_points, hand_points,
                                             config.max_penetration)
        keep = placed["penetration"] <= config.max_penetration
        counts["collision_free"] += int(keep.sum())
        found.append({k: v[keep] for k, v in placed.items()})
    out = {k: torch.cat([f[k] for f in found])[:config.num_candidates] for k in found[0]} if found else None
    info = dict(counts, reason="", seconds=time.perf_counter() - started)
    if out is None or not len(out["width"]):
        info["reason"] = _empty_reason(counts, narrowest, pads, config)
        out = _empty_fields(hand.dof)
    info.update({k: out[k] for k in ("width", "cone_angles", "penetration", "depth", "approach_angle")})
    return _to_grasp(hand, obj, pads, out), info


def _check_depth(config: AntipodalConfig, pads: PadGeometry) -> None:
    if max(abs(d) for d in config.depth_range) > pads.half_length:
        raise InvalidInputError(
            f"AntipodalConfig.depth_range={config.depth_range} leaves the pads: the contacts must stay within "
            f"+-{pads.half_length * 1000:.1f} mm of the pad centre")


def _object_points(obj, config: AntipodalConfig, generator: torch.Generator) -> torch.Tensor:
    """(N, 3) object points for the hand-SDF check: ``object_points`` area samples, the mesh's
    vertices when there are at most that many (a box's corners), and its sharp edges sampled
    every ``edge_spacing`` (the deepest point of an object inside a flat hand face lies on one)."""
    points, _ = obj.sample_surface(config.object_points, generator=generator, dtype=torch.float64)
    vertices = np.asarray(obj.mesh.vertices, dtype=np.float64)
    extra = [vertices] if len(vertices) <= config.object_points else []
    extra.append(_sharp_edge_points(obj.mesh, config.edge_spacing))
    return torch.cat([points, *(torch.from_numpy(x) for x in extra)])


def _hand_points(hand, spacing: float) -> torch.Tensor:
    """(N, 3) points on the hand's collision primitives, root frame, open pose: about one per
    ``spacing``^2 of surface (at least 8 per primitive), the vertices and the sharp edges
    (every ``spacing / 3``) of each primitive's mesh, where a box's deepest point lies."""
    q = hand.canonical_open_pose().double()[None]
    pose = hand.pose(torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64), q)
    T = pose.primitive_poses()[0].numpy()
    out = []
    for k, p in enumerate(hand.primitives):
        mesh = primitive_mesh(p.kind, p.size)
        local, _ = trimesh.sample.sample_surface(mesh, max(8, math.ceil(mesh.area / spacing**2)), seed=k)
        local = np.concatenate([np.asarray(local), mesh.vertices, _sharp_edge_points(mesh, spacing / 3)])
        out.append(local @ T[k, :3, :3].T + T[k, :3, 3])
    return torch.from_numpy(np.concatenate(out))


def _sharp_edge_points(mesh: trimesh.Trimesh, spacing: float) -> np.ndarray:
    """(N, 3) points every ``spacing`` (or closer) along the edges whose faces meet at more than
    30 degrees, end points excluded."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    ends = vertices[mesh.face_adjacency_edges[mesh.face_adjacency_angles > math.radians(30.0)]]  # (E, 2, 3)
    steps = np.ceil(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=-1) / spacing).astype(int)
    parts = [e[0] + (np.arange(1, k) / k)[:, None] * (e[1] - e[0]) for e, k in zip(ends, steps)]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def _antipodal_pairs(obj, n: int, config: AntipodalConfig, open_gap: float, generator: torch.Generator,
                     counts: dict) -> dict:
    """Cast ``n`` rays; the antipodal pairs found: p1, n1, p2, n2 (M, 3), width (M,), cone_angles
    (M, 2) and fits (M,), whether the width suits a gripper opening to ``open_gap``."""
    p1, n1 = obj.sample_surface(n, generator=generator, dtype=torch.float64)
    direction = _ray_directions(-n1, config.ray_spread * config.cone_angle, generator)
    counts["samples"] += n
    vertices, faces = np.ascontiguousarray(obj.mesh.vertices), np.ascontiguousarray(obj.mesh.faces, dtype=np.int64)
    face_normals = np.asarray(obj.mesh.face_normals)
    hit, p2, n2 = np.zeros(n, bool), np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(n):
        hits = igl.ray_mesh_intersect(p1[i].numpy(), direction[i].numpy(), vertices, faces) or []
        exits = [(f, t) for f, t, _, _ in hits if t > _RAY_START]
        if exits:
            f, t = exits[0]
            hit[i], p2[i], n2[i] = True, p1[i].numpy() + t * direction[i].numpy(), face_normals[f]
    counts["ray_hits"] += int(hit.sum())
    keep = torch.from_numpy(hit)
    p1, n1, p2, n2 = p1[keep], n1[keep], torch.from_numpy(p2[hit]), torch.from_numpy(n2[hit])
    axis = p2 - p1
    width = axis.norm(dim=-1)
    axis = axis / width.clamp_min(1e-12)[:, None]
    cones = torch.stack([_angle(axis, -n1), _angle(-axis, -n2)], dim=-1)
    antipodal = (cones < config.cone_angle).all(dim=-1)
    counts["antipodal"] += int(antipodal.sum())
    pairs = {"p1": p1, "n1": n1, "p2": p2, "n2": n2, "width": width, "cone_angles": cones}
    pairs = {k: v[antipodal] for k, v in pairs.items()}
    pairs["fits"] = (pairs["width"] >= config.min_width) & (pairs["width"] + config.width_margin <= open_gap)
    return pairs


def _ray_directions(axis: torch.Tensor, half_angle: float, generator: torch.Generator) -> torch.Tensor:
    """(M, 3) unit directions uniform (by solid angle) within ``half_angle`` of unit ``axis`` (M, 3)."""
    if half_angle <= 0:
        return axis.clone()
    m = len(axis)
    cos_t = 1.0 - torch.rand(m, generator=generator, dtype=axis.dtype) * (1.0 - math.cos(half_angle))
    phi = 2 * math.pi * torch.rand(m, generator=generator, dtype=axis.dtype)
    e1, e2 = _perpendicular_basis(axis)
    sin_t = (1.0 - cos_t**2).clamp_min(0).sqrt()
    return cos_t[:, None] * axis + sin_t[:, None] * (torch.cos(phi)[:, None] * e1 + torch.sin(phi)[:, None] * e2)


def _perpendicular_basis(axis: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Two unit vectors (M, 3) completing unit ``axis`` (M, 3) to a right-handed frame."""
    helper = torch.zeros_like(axis)
    use_y = axis[:, 0].abs() > 0.9
    helper[~use_y, 0], helper[use_y, 1] = 1.0, 1.0
    e1 = torch.linalg.cross(axis, helper)
    e1 = e1 / e1.norm(dim=-1, keepdim=True)
    return e1, torch.linalg.cross(axis, e1)


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(M,) angle between unit vectors (M, 3), accurate near 0 (atan2 of |a x b| and a . b)."""
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


def _place(pads: PadGeometry, pairs: dict, config: AntipodalConfig, generator: torch.Generator) -> dict:
    """Expand M pairs into M * A placements: rotation (., 3, 3), translation (., 3), joints (., K),
    plus the pair fields repeated, depth and approach_angle."""
    a = config.approach_samples
    m = len(pairs["width"])
    axis = (pairs["p2"] - pairs["p1"]) / pairs["width"][:, None]
    e1, e2 = _perpendicular_basis(axis)
    phase = torch.rand(m, 1, generator=generator, dtype=torch.float64) * (2 * math.pi / a)
    angle = (phase + torch.arange(a, dtype=torch.float64) * (2 * math.pi / a)).reshape(-1)  # (M A,)
    lo, hi = config.depth_range
    depth = lo + (hi - lo) * torch.rand(m * a, generator=generator, dtype=torch.float64)
    out = {k: v.repeat_interleave(a, dim=0) for k, v in pairs.items()}
    axis, e1, e2 = (v.repeat_interleave(a, dim=0) for v in (axis, e1, e2))
    approach = torch.cos(angle)[:, None] * e1 + torch.sin(angle)[:, None] * e2
    frame = torch.stack([axis, approach, torch.linalg.cross(axis, approach)], dim=-1)  # images of the pad basis
    basis = torch.from_numpy(pads.basis)
    rotation = frame @ basis.T  # R_object_root
    centre, approach_root = torch.from_numpy(pads.centre), torch.from_numpy(pads.approach)
    midpoint_root = centre - depth[:, None] * approach_root  # where the pair's midpoint sits in the root frame
    midpoint = 0.5 * (out["p1"] + out["p2"])
    out.update(rotation=rotation, translation=midpoint - (rotation @ midpoint_root[..., None])[..., 0],
               joints=torch.from_numpy(pads.joints_for_gap(out["width"].numpy())),
               depth=depth, approach_angle=angle)
    return out


def _penetration(hand, obj, pads: PadGeometry, placed: dict, object_points: torch.Tensor,
                 hand_points: torch.Tensor, limit: float) -> torch.Tensor:
    """(B,) open-pose penetration depth (m, >= 0): the larger of hand-primitive samples inside the
    object (object SDF) and object points inside the hand primitives (hand SDF). The second,
    dearer test runs only where the first stays within ``limit`` (elsewhere the result is the
    first's depth, already above ``limit``)."""
    R, t = placed["rotation"], placed["translation"]
    points = hand_points @ R.transpose(1, 2) + t[:, None]  # (B, N, 3) object frame
    lo, hi = (torch.from_numpy(v) for v in obj.bounds)
    near = ((points >= lo) & (points <= hi)).all(dim=-1)
    depth = torch.zeros(len(R), dtype=points.dtype)
    if near.any():
        inside_object = torch.zeros_like(near, dtype=points.dtype)
        inside_object[near] = (-obj.signed_distance(points[near])).clamp_min(0.0)
        depth = inside_object.max(dim=1).values
    rest = torch.nonzero(depth <= limit)[:, 0]
    if len(rest):
        q_open = torch.from_numpy(pads.open_joints).expand(len(rest), -1)
        pose = hand.pose(R[rest], t[rest], q_open)
        inside_hand = pose.signed_distance(object_points.expand(len(rest), -1, -1).contiguous(), max_distance=0.0)
        depth[rest] = torch.maximum(depth[rest], (-inside_hand.min(dim=1).values).clamp_min(0.0))
    return depth


def _empty_fields(k: int) -> dict:
    """The fields of :func:`_place`'s output for zero grasps (float64, like a non-empty one)."""
    shapes = {"rotation": (3, 3), "translation": (3,), "joints": (k,), "p1": (3,), "n1": (3,), "p2": (3,),
              "n2": (3,), "width": (), "cone_angles": (2,), "penetration": (), "depth": (), "approach_angle": ()}
    return {name: torch.zeros(0, *shape, dtype=torch.float64) for name, shape in shapes.items()}


def _empty_reason(counts: dict, narrowest: float, pads: PadGeometry, config: AntipodalConfig) -> str:
    usable = pads.open_gap - config.width_margin
    if counts["antipodal"] == 0:
        return (f"no antipodal pair among {counts['samples']} surface samples at friction {config.friction}: "
                "raise AntipodalConfig.friction or max_pairs, or check that the mesh is closed")
    if counts["fitting"] == 0:
        if narrowest + config.width_margin > pads.open_gap:
            return (f"the object is too large for the {pads.open_gap * 1000:.0f} mm gripper everywhere: the "
                    f"narrowest of {counts['antipodal']} antipodal pairs is {narrowest * 1000:.1f} mm wide, the usable "
                    f"opening {usable * 1000:.1f} mm (open gap - width_margin)")
        return (f"every antipodal pair that fits the gripper is narrower than min_width = "
                f"{config.min_width * 1000:.1f} mm; lower AntipodalConfig.min_width")
    return (f"all {counts['placed']} placed grasps penetrate the object by more than "
            f"{config.max_penetration * 1000:.1f} mm in the open pose (the palm or finger bodies hit it): "
            "raise max_pairs, approach_samples or max_penetration")


def _to_grasp(hand, obj, pads: PadGeometry, out: dict) -> Grasp:
    b = len(out["width"])
    f32 = torch.float32
    return Grasp(
        hand=hand.name, rotation=out["rotation"].to(f32), translation=out["translation"].to(f32),
        joints=out["joints"].to(f32), joint_names=hand.joint_names,
        pregrasp_joints=torch.from_numpy(pads.open_joints).to(f32).expand(b, -1).contiguous(),
        squeeze_joints=torch.from_numpy(pads.closed_joints).to(f32).expand(b, -1).contiguous(),
        contacts=torch.stack([out["p1"], out["p2"]], dim=1).to(f32),
        normals=torch.stack([out["n1"], out["n2"]], dim=1).to(f32), object_id=obj.name)


class NoCandidatesError(InvalidInputError):
    """No antipodal candidate survives on an object (e.g. wider than the gripper everywhere)."""


# What `equigrasp synth --hand panda` samples: a cone twice as wide as the physical one, drawn
# across all of it, so that a shard holds positives AND negatives near the decision boundary
# (GDN's evaluator and ACRONYM-style training need both; the default config gives ~90 %
# positives). Measured lift-test positive rates: BENCHMARKS.md ("Synthesis").
DATASET_CONFIG = AntipodalConfig(num_candidates=256, friction=1.0, ray_spread=1.0)
PANDA_JUDGES = ("lift", "shake")  # the tests (judge registry names) that can label a panda shard, the default first


def panda_shard(object_id: str, config: AntipodalConfig = AntipodalConfig(), lift: LiftConfig = _DEFAULT_LIFT, *,
                seed: int = 0, judge_preset: str = "default", judge_name: str = "lift", workers: int | None = None):
    """Antipodal candidates on ``object_id``, labelled by the lift-and-shake test, as a Shard.

    ``success`` / ``reason`` are the verdicts of ``judge_name`` (positives and negatives kept):
    the lift-and-shake test (``"lift"``, the default) or the shared shake test (``"shake"``).
    Metrics (B rows): ``width``, ``cone_angle`` (the larger of the two, rad), ``penetration``
    (open pose, m), ``lift_displacement`` (m), ``lift_time_held`` (s), and the shared judge's
    verdict ``judge_<preset>`` (0/1) with ``shake_displacement``, ``shake_rotation`` and
    ``shake_passed`` (B, 6); labelled by the shake test, also the lift test's verdict
    ``judge_lift`` (0/1). Attrs: both configs, seed, ``judge_name``, sampling counts, seconds per
    stage.

    Args:
        object_id: a built-in object id, e.g. ``"primitives/box_x100_y060_z025"``.
        seed: base seed; the generator of sampling (and of random lift orientations) is seeded
            with :func:`~equigrasp.data.synthesis.pipeline.object_seed` of it and the object id.
        judge_preset: preset of :func:`equigrasp.sim.judge_grasps` (run serially).
        judge_name: which test labels the candidates, ``"lift"`` or ``"shake"`` (the names of
            the judge registry, :mod:`equigrasp.eval.judges`).
        workers: processes for the lift test (default: all CPUs).

    Raises:
        NoCandidatesError (an InvalidInputError): no candidate survives (the message says which
            stage emptied, e.g. the object is too large for the gripper everywhere).
    """
    from equigrasp.data.shards import Shard
    from equigrasp.data.synthesis.pipeline import object_seed
    from equigrasp.hands import get_hand
    from equigrasp.objects import load_object
    from equigrasp.sim import judge_grasps, preset_record

    if judge_name not in PANDA_JUDGES:
        raise InvalidInputError(f"panda_shard(judge_name={judge_name!r}): choose one of {', '.join(PANDA_JUDGES)}")
    hand, obj = get_hand("panda"), load_object(object_id)
    generator = torch.Generator().manual_seed(object_seed(seed, object_id))
    grasps, info = antipodal_candidates(hand, obj, config, generator=generator)
    if not len(grasps):
        raise NoCandidatesError(f"panda_shard({object_id!r}): no grasp candidate: {info['reason']}")
    started = time.perf_counter()
    lifted = lift_and_shake(grasps, obj, lift, hand=hand, workers=workers, generator=generator)
    lift_seconds = time.perf_counter() - started
    started = time.perf_counter()
    judged = judge_grasps(grasps, obj, judge_preset, hand=hand, backend="serial")
    judge_seconds = time.perf_counter() - started
    metrics = {
        "width": info["width"].numpy(), "cone_angle": info["cone_angles"].amax(dim=-1).numpy(),
        "penetration": info["penetration"].numpy(),
        "lift_displacement": np.array([r.displacement for r in lifted]),
        "lift_time_held": np.array([r.time_held for r in lifted]),
        f"judge_{judge_preset}": np.array([r.success for r in judged], dtype=np.float32),
        "shake_displacement": np.stack([r.displacements for r in judged]),
        "shake_rotation": np.stack([r.rotations for r in judged]),
        "shake_passed": np.stack([r.passed for r in judged]).astype(np.float32),
        f"sim_penetration_{judge_preset}": np.array([r.penetration for r in judged], dtype=np.float32),
    }
    labels = lifted
    if judge_name == "shake":
        labels = judged
        metrics["judge_lift"] = np.array([r.success for r in lifted], dtype=np.float32)
    counts = {k: info[k] for k in ("samples", "ray_hits", "antipodal", "fitting", "placed", "collision_free")}
    attrs = {"generator": "antipodal", "hand": hand.name, "seed": seed, "judge_preset": judge_preset,
             "judge_name": judge_name, "judge_presets": {judge_preset: preset_record(judge_preset)},
             "antipodal_config": dataclasses.asdict(config), "lift_config": dataclasses.asdict(lift),
             "counts": counts, "seconds": info["seconds"] + lift_seconds + judge_seconds,
             "stage_seconds": {"sampling": info["seconds"], "lift": lift_seconds, "judge": judge_seconds}}
    return Shard(grasp=grasps, success=np.array([r.success for r in labels], dtype=bool),
                 reason=tuple(r.reason for r in labels), metrics=metrics, attrs=attrs)
