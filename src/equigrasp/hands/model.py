"""`HandModel`: kinematics, surface and contact points, collision primitives of one hand."""

from __future__ import annotations

import mujoco
import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.geometry.se3 import se3_to_matrix
from equigrasp.hands import collision, points
from equigrasp.hands.meshes import visual_meshes
from equigrasp.hands.mjcf import build_chain, subtree_bodies
from equigrasp.hands.pose import HandPose, PoseBuffers, primitive_groups
from equigrasp.hands.spec import HandSpec


class HandModel:
    """One hand: batched differentiable forward kinematics and the geometry built on it.

    Grasp convention (binding for every module and file format):

    * A grasp is ``rotation`` (B, 3, 3) and ``translation`` (B, 3): the pose
      ``T_object_root = [rotation | translation]`` of the hand model's ROOT BODY (named in
      :attr:`root_body`, as defined in the hand's MJCF/URDF) in the object frame, and
      ``joints`` (B, K) in the order of :attr:`joint_names`.
    * ``joint_names`` are the model file's own joint names, in the model's kinematic-tree
      (depth-first) order, i.e. MuJoCo's joint order. Shadow: ``robot0:WRJ1, robot0:WRJ0,
      robot0:FFJ3..0, MFJ3..0, RFJ3..0, LFJ4..0, THJ4..0`` (24); the root is
      ``robot0:hand mount``, whose fixed world pose in ``reach.xml`` is dropped: everything is
      relative to that body. Limits (K, 2) are the model's joint ranges (rad, or m for slides).
    * Frames named in results: ``T_object_link`` (B, L, 4, 4) in the order of
      :attr:`link_names` (the root's subtree in MuJoCo body order, root first).
    * :attr:`palm_normal` (out of the palm toward a grasped object) and
      :attr:`approach_direction` (the direction the hand moves toward an object) are unit
      vectors in the root frame, at zero joint angles of any joint between root and palm.

    Geometry (all fixed at build time, deterministic, stored in link frames and moved by FK):

    * surface points (P of them, :attr:`surface_link_index`): the exposed visual surface
      sampled with a fixed seed and spread by farthest-point sampling, the budget split over
      links by exposed visual area (:mod:`equigrasp.hands.points`);
    * contact candidates (C, :attr:`contact_link_index`) with outward normals: on the declared
      contact links (middle and distal phalanges, palm), points ON THE COLLISION SURFACE (exposed
      visual-surface samples projected onto the link's primitives; normals are the SDF
      gradient) whose normal is within 50 degrees of the link's declared pad direction (palmar
      side), outside every other link's primitives in the open pose (:mod:`~equigrasp.hands.points`);
    * :attr:`primitives`: the collision geoms as spheres, capsules, boxes, cylinders (mesh geoms
      replaced by an enclosing box or capsule); :meth:`signed_distance` is the minimum of their
      exact signed distances, negative inside (:mod:`equigrasp.hands.collision`). The
      simulation model collides with exactly these primitives (:mod:`equigrasp.hands.sim`);
    * :attr:`self_collision_pairs`: link pairs that may collide with each other (non-adjacent,
      not excluded by the model file, not already overlapping in the open pose); the
      simulation model excludes every other pair, so both see the same pairs;
    * :attr:`fingertip_names` and :meth:`fingertip_frames`: one frame per finger near the tip.

    All pose-taking methods accept float32 or float64 inputs on any device and compute in that
    dtype (link offsets inside pytorch_kinematics are float32, so float64 FK agrees with MuJoCo
    to ~1e-7 m, not to machine precision); gradients flow to rotation, translation and joints.
    Build one with :func:`equigrasp.hands.get_hand`.
    """

    def __init__(self, spec: HandSpec):
        self.spec = spec
        self.name = spec.name
        self.root_body = spec.root_body
        model = spec.load().compile()
        self._mj_model = model
        bodies = subtree_bodies(model, spec.root_body)
        link_of_body = {b: i for i, b in enumerate(bodies)}
        body_of_name = {model.body(b).name: b for b in bodies}
        self.link_names: tuple[str, ...] = tuple(body_of_name)
        self.link_parents: tuple[int, ...] = tuple(
            link_of_body.get(int(model.body_parentid[b]), -1) for b in bodies)
        self.joint_names: tuple[str, ...] = tuple(model.joint(j).name for j in range(model.njnt))
        self.joint_limits = torch.tensor(np.asarray(model.jnt_range), dtype=torch.float32)
        self.palm_normal = _unit(spec.palm_normal)
        self.approach_direction = _unit(spec.approach_direction)
        self.fingertip_names: tuple[str, ...] = tuple(f.name for f in spec.fingertips)

        samples = points.link_samples(model, bodies)
        weights = {body_of_name[n]: w for n, w in spec.surface_weights.items()}
        self.surface = points.surface_points(samples, link_of_body, spec.surface_points, weights)
        self.primitives: tuple[collision.Primitive, ...] = tuple(
            collision.collision_primitives(model, link_of_body))
        self.contacts = points.contact_candidates(samples, body_of_name, link_of_body, spec.contact_links,
                                                  self.primitives, self._open_pose_link_frames(bodies))
        self._tips = _fingertip_table(spec, self.link_names)
        self._buffers: dict[tuple, PoseBuffers] = {}
        self._link_meshes: dict[str, trimesh.Trimesh] | None = None
        self.self_collision_pairs: tuple[tuple[str, str], ...] = self._find_self_collision_pairs(model)

    # ----------------------------------------------------------------- sizes and names
    @property
    def mj_model(self) -> mujoco.MjModel:
        """The compiled model of the hand alone, as its file defines it (root at the origin);
        for simulation use :meth:`mujoco_model`."""
        return self._mj_model

    @property
    def dof(self) -> int:
        """K, the number of joints."""
        return len(self.joint_names)

    def link_index(self, name: str) -> int:
        """Index of link ``name`` in :attr:`link_names`."""
        if name not in self.link_names:
            raise UnknownNameError(f"hand {self.name!r} has no link {name!r}; links: {', '.join(self.link_names)}")
        return self.link_names.index(name)

    @property
    def self_collision_link_index(self) -> torch.Tensor:
        """(S, 2) link indices of :attr:`self_collision_pairs`."""
        pairs = [(self.link_index(a), self.link_index(b)) for a, b in self.self_collision_pairs]
        return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2)

    @property
    def surface_link_index(self) -> torch.Tensor:
        """(P,) link index (into :attr:`link_names`) of each surface point."""
        return torch.as_tensor(self.surface.link_index)

    @property
    def contact_link_index(self) -> torch.Tensor:
        """(C,) link index of each contact candidate."""
        return torch.as_tensor(self.contacts.link_index)

    def canonical_open_pose(self) -> torch.Tensor:
        """(K,) float32: the spec's open pose (fingers open), other joints 0, clipped into limits."""
        unknown = set(self.spec.open_pose) - set(self.joint_names)
        if unknown:
            raise InvalidInputError(f"open pose names unknown joints {sorted(unknown)} of {self.name!r}")
        q = torch.tensor([self.spec.open_pose.get(n, 0.0) for n in self.joint_names])
        return torch.minimum(torch.maximum(q, self.joint_limits[:, 0]), self.joint_limits[:, 1])

    # ----------------------------------------------------------------- posed geometry
    def pose(self, rotation: torch.Tensor, translation: torch.Tensor, joints: torch.Tensor,
             analytical_grad: bool = True) -> HandPose:
        """Run FK once; the returned :class:`HandPose` gives every posed quantity from it.

        Args:
            rotation: (B, 3, 3), translation: (B, 3): T_object_root. joints: (B, K).
            analytical_grad: joint gradients from pytorch_kinematics' geometric Jacobian
                (fast, first order only); False replays autograd (needed for second
                derivatives, e.g. ``create_graph=True``).
        """
        _check_pose(rotation, translation, joints, self.dof, self.name)
        buffers = self._pose_buffers(joints.dtype, joints.device)
        T_root_link = buffers.chain.forward_kinematics_tensor(joints[:, buffers.joint_order],
                                                              analytical_grad=analytical_grad)
        T_root_link = T_root_link[buffers.frame_index].transpose(0, 1)  # (B, L, 4, 4)
        T_object_root = se3_to_matrix(rotation, translation)
        return HandPose(T_object_root[:, None] @ T_root_link, buffers)

    def forward_kinematics(self, rotation, translation, joints) -> torch.Tensor:
        """T_object_link (B, L, 4, 4), links in :attr:`link_names` order."""
        return self.pose(rotation, translation, joints).links

    def surface_points(self, rotation, translation, joints) -> torch.Tensor:
        """(B, P, 3) visual-surface points in the object frame (link of each: :attr:`surface_link_index`)."""
        return self.pose(rotation, translation, joints).surface_points()

    def contact_candidates(self, rotation, translation, joints) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, 3) pad points and (B, C, 3) their outward unit normals, object frame."""
        return self.pose(rotation, translation, joints).contact_candidates()

    def fingertip_frames(self, rotation, translation, joints) -> torch.Tensor:
        """(B, F, 4, 4) T_object_fingertip in :attr:`fingertip_names` order."""
        return self.pose(rotation, translation, joints).fingertip_frames()

    def signed_distance(self, points_object, rotation, translation, joints,
                        max_distance: float | None = None) -> torch.Tensor:
        """(B, N) signed distance (m, negative inside) of ``points_object`` (B, N, 3) to the hand's
        primitives; exact below ``max_distance``, clamped to it above (see :meth:`HandPose.signed_distance`)."""
        return self.pose(rotation, translation, joints).signed_distance(points_object, max_distance)

    def link_meshes(self) -> dict[str, trimesh.Trimesh]:
        """Link name -> its visual mesh in the link frame (links without one are left out).

        Pose a link's mesh with ``forward_kinematics(...)[b, link_index(name)]``. For drawing;
        built on first call and cached.
        """
        if self._link_meshes is None:
            bodies = subtree_bodies(self._mj_model, self.root_body)
            by_body = visual_meshes(self._mj_model, bodies)
            self._link_meshes = {self._mj_model.body(b).name: m for b, m in by_body.items()}
        return {name: mesh.copy() for name, mesh in self._link_meshes.items()}

    # ----------------------------------------------------------------- simulation
    def mujoco_spec(self, **options) -> mujoco.MjSpec:
        """A fresh simulation spec of this hand; see :func:`equigrasp.hands.sim.simulation_spec`."""
        from equigrasp.hands.sim import simulation_spec

        return simulation_spec(self, **options)

    def mujoco_model(self, **options):
        """Compiled simulation model and its index; see :func:`equigrasp.hands.sim.simulation_model`."""
        from equigrasp.hands.sim import simulation_model

        return simulation_model(self, **options)

    # ----------------------------------------------------------------- internals
    def _pose_buffers(self, dtype: torch.dtype, device: torch.device) -> PoseBuffers:
        key = (dtype, str(device))
        if key not in self._buffers:
            chain = build_chain(self._mj_model, self.root_body, dtype).to(device=device)
            names = chain.get_joint_parameter_names()
            order = torch.tensor([self.joint_names.index(n) for n in names], device=device)
            frame = torch.tensor([chain.frame_to_idx[n] for n in self.link_names], device=device)
            self._buffers[key] = PoseBuffers(
                chain=chain, joint_order=order, frame_index=frame,
                surface=self.surface.tensors(dtype, device), contacts=self.contacts.tensors(dtype, device),
                tip_link=torch.as_tensor(self._tips[0], device=device),
                T_link_tip=torch.as_tensor(self._tips[1], dtype=dtype, device=device),
                primitives=primitive_groups(self.primitives, dtype, device))
        return self._buffers[key]

    def _open_pose_link_frames(self, bodies: list[int]) -> np.ndarray:
        """(L, 4, 4) T_root_link in the canonical open pose, from MuJoCo's kinematics."""
        model, data = self._mj_model, mujoco.MjData(self._mj_model)
        data.qpos[model.jnt_qposadr[:model.njnt]] = self.canonical_open_pose().double().numpy()
        mujoco.mj_kinematics(model, data)
        T = np.tile(np.eye(4), (len(bodies), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = data.xmat[bodies].reshape(-1, 3, 3), data.xpos[bodies]
        return T

    def _find_self_collision_pairs(self, model: mujoco.MjModel) -> tuple[tuple[str, str], ...]:
        """Non-adjacent link pairs with primitives, minus the model's contact excludes and pairs
        whose primitives already overlap in the canonical open pose."""
        has = [False] * len(self.link_names)
        for p in self.primitives:
            has[p.link] = True
        index = {n: i for i, n in enumerate(self.link_names)}
        excluded = {frozenset((index[model.body(int(model.exclude_signature[k]) >> 16).name],
                               index[model.body(int(model.exclude_signature[k]) & 0xFFFF).name]))
                    for k in range(model.nexclude)}
        candidates = collision.self_collision_pairs(list(self.link_parents), has, excluded)
        overlapping = self._overlapping_at_open_pose()
        return tuple((self.link_names[i], self.link_names[j]) for i, j in candidates
                     if frozenset((i, j)) not in overlapping)

    def _overlapping_at_open_pose(self) -> set[frozenset[int]]:
        q = self.canonical_open_pose().double()[None]
        pose = self.pose(torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64), q)
        surface, owner = collision.primitive_surface_samples(self.primitives, pose.primitive_poses()[0])
        per_link = pose.link_signed_distance(surface[None])[0]  # (L, N)
        hits = per_link < -1e-6
        return {frozenset((int(a), int(owner[n]))) for a, n in zip(*torch.nonzero(hits, as_tuple=True))
                if int(a) != int(owner[n])}


def _unit(v) -> torch.Tensor:
    v = torch.tensor(v, dtype=torch.float32)
    return v / v.norm()


def _fingertip_table(spec: HandSpec, link_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    links, transforms = [], []
    for tip in spec.fingertips:
        if tip.link not in link_names:
            raise InvalidInputError(f"fingertip {tip.name!r}: no link {tip.link!r} in hand {spec.name!r}")
        T = np.eye(4)
        T[:3, 3] = tip.offset
        links.append(link_names.index(tip.link))
        transforms.append(T)
    return np.asarray(links, np.int64), np.stack(transforms)


def _check_pose(rotation, translation, joints, dof: int, name: str) -> None:
    for label, value in (("rotation", rotation), ("translation", translation), ("joints", joints)):
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            raise InvalidInputError(f"{label} must be a floating-point torch.Tensor, got {type(value).__name__}")
    b = joints.shape[0] if joints.dim() == 2 else -1
    if rotation.shape != (b, 3, 3) or translation.shape != (b, 3) or joints.shape != (b, dof):
        raise InvalidInputError(
            f"hand {name!r} expects rotation (B, 3, 3), translation (B, 3), joints (B, {dof}); got "
            f"{tuple(rotation.shape)}, {tuple(translation.shape)}, {tuple(joints.shape)} "
            "(add a batch dimension with x[None] for one grasp)")
    if not (rotation.dtype == translation.dtype == joints.dtype):
        raise InvalidInputError(f"rotation, translation and joints must share a dtype; got "
                                f"{rotation.dtype}, {translation.dtype}, {joints.dtype}")
