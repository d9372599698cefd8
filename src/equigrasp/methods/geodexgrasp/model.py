"""GeoDexGrasp: SIM(3) features -> wrist rotation by IPDF on SO(3) -> translation and joints by
diffusion in the rotation's frame (paper: p(g | X) = p(R | xi) p(t, theta | X, R, zeta)).

Frames (column convention, object frame of the input cloud X): the encoder gives the centroid
c = Theta_c. For a wrist rotation R the canonical cloud is ``x_hat = R^T (x - c)`` and the
canonical translation ``t_hat = R^T (t - c)`` (paper: X^ = X R^-1, t^ = t R^-1); stage 3
denoises ``h = (t_hat, theta)``, normalised by a :class:`~equigrasp.models.normalizer.Normalizer`
fitted on the training grasps. Because c and the IPDF samples are equivariant and stage 3 sees
only canonical quantities, ``sample(Q X + tau)`` returns exactly Q-moved grasps for the same
generator state (tested with :mod:`equigrasp.eval.equivariance`).

The coupled baseline (:mod:`equigrasp.methods.coupled`) is a subclass that replaces both stages
with one Euclidean diffusion over ``(6D rotation, t - c, theta)``: it overrides the few methods
below that say what is diffused in which frame (:meth:`GeoDexGrasp.canonical`,
:meth:`~GeoDexGrasp.pose_vector`, :meth:`~GeoDexGrasp.split_pose`, ...).

Training stages (``batch["stage"]``): ``"rotation"`` (IPDF NLL + directions), ``"pose"``
(noise + contact + penetration), ``"joint"`` (both; the paper's fine-tuning).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from equigrasp._io import atomic_path, atomic_write
from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.pointcloud import estimate_normals
from equigrasp.geometry.so3 import orthonormality
from equigrasp.grasp import Grasp
from equigrasp.methods.base import CONFIG_FILE, check_cloud
from equigrasp.methods.geodexgrasp.config import LOCAL_CLIP, LOCAL_UNIT, GeoDexGraspConfig
from equigrasp.models.denoiser import PoseDenoiser
from equigrasp.models.diffusion import make_sampler, sample_loop
from equigrasp.models.directions import DirectionExtractor
from equigrasp.models.ipdf import EquivariantIPDF
from equigrasp.models.normalizer import Normalizer
from equigrasp.models.sim3 import SIM3Encoder, Sim3Features
from equigrasp.models.vn import VNLinear
from equigrasp.models.vn_denoiser import VNPoseDenoiser
from equigrasp.physics.contact import (
    contact_encouragement_loss,
    normal_signed_penetration_loss,
)
from equigrasp.physics.penetration import nearest_object_points, normal_signed_distance

METHOD = "geodexgrasp"
WEIGHTS_FILE = "model.safetensors"
STAGES = ("rotation", "pose", "joint")


class GeoDexGrasp(torch.nn.Module):
    """The GeoDexGrasp :class:`~equigrasp.methods.base.GraspGenerator`.

    Args:
        config: a :class:`GeoDexGraspConfig` (or its dict); None: the defaults (ShadowHand).
    """

    method = METHOD  # the "method" of the saved config.json
    config_class = GeoDexGraspConfig
    stages = STAGES  # what it trains, in order (the coupled baseline has no rotation stage)

    def __init__(self, config: GeoDexGraspConfig | Mapping | None = None):
        super().__init__()
        if isinstance(config, Mapping):
            config = self.config_class.from_dict(dict(config))
        self.config = cfg = self.config_class() if config is None else config
        require(isinstance(cfg, self.config_class),
                f"{type(self).__name__} takes a {self.config_class.__name__}, got {type(cfg).__name__}")
        from equigrasp.hands import get_hand

        self.hand = get_hand(cfg.hand)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.encoder = SIM3Encoder(cfg.encoder)
            self.direction_head = VNLinear(cfg.encoder.dim, 3) if cfg.directions == "learned" else None
            self.ipdf = EquivariantIPDF(cfg.ipdf_config) if "rotation" in self.stages else None
        if cfg.stage3 == "vn":
            self.denoiser = VNPoseDenoiser(cfg.denoiser_config, seed=cfg.seed)
        else:
            self.denoiser = PoseDenoiser(cfg.denoiser_config, seed=cfg.seed)
        self.direction_extractor: DirectionExtractor | None = None  # directions="external": use_directions
        self.normalizer = Normalizer(cfg.pose_dim)
        surface = self.hand.surface_points(torch.eye(3)[None], torch.zeros(1, 3), self.hand.canonical_open_pose()[None])
        step = max(1, surface.shape[1] // cfg.hand_points)
        self.register_buffer("hand_point_index", torch.arange(0, surface.shape[1], step)[:cfg.hand_points],
                             persistent=False)
        self.register_buffer("joint_limits", self.hand.joint_limits.float(), persistent=False)

    # ------------------------------------------------------------------ conditioning
    def features(self, points: torch.Tensor) -> Sim3Features:
        """The SIM(3) encoder on ``points (B, N, 3)`` (object frame)."""
        return self.encoder(points)

    def use_directions(self, extractor: DirectionExtractor) -> GeoDexGrasp:
        """Attach the Theta_d source of ``directions="external"`` (not saved with the weights)."""
        require(self.config.directions == "external",
                f"this model's directions are {self.config.directions!r}; build it with directions='external'")
        require(callable(extractor), f"extractor must be callable, got {type(extractor).__name__}")
        self.direction_extractor = extractor
        return self

    def directions(self, features: Sim3Features, points: torch.Tensor) -> torch.Tensor | None:
        """Theta_d (B, 3, 3): three unit interaction directions (rows) of ``points (B, N, 3)``;
        None when the config has none."""
        if self.config.directions == "none":
            return None
        if self.config.directions == "external":
            require(self.direction_extractor is not None,
                    "directions='external' needs a direction model: call model.use_directions(extractor) "
                    "(see equigrasp.models.directions)")
            d = self.direction_extractor(points)
            require(isinstance(d, torch.Tensor) and d.shape == (points.shape[0], 3, 3),
                    f"the direction extractor must return ({points.shape[0]}, 3, 3), got {getattr(d, 'shape', d)}")
            return d.to(points.dtype)
        d = self.direction_head(features.equivariant)
        return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-8)

    def xi(self, features: Sim3Features, directions: torch.Tensor | None) -> torch.Tensor:
        """(B, V, 3) the pose-related conditioning {Theta_e, Theta_d} of the IPDF (Theta_d detached:
        the directions are trained by their own loss, as PointSO is frozen in the paper); fixed
        vectors (the object-frame axes, repeated) when ``condition_rotation`` is off."""
        if not self.config.condition_rotation:
            fixed = torch.eye(3, dtype=features.equivariant.dtype).repeat(self.config.num_vectors // 3 + 1, 1)
            return fixed[:self.config.num_vectors].expand(features.equivariant.shape[0], -1, -1)
        if directions is None:
            return features.equivariant
        return torch.cat([features.equivariant, directions.detach()], dim=1)

    def canonical(self, points: torch.Tensor, normals: torch.Tensor | None, features: Sim3Features,
                  rotation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Points (Bc, N, 3) -> ``R^T (x - c)`` (B, N, 3) for rotations (B, 3, 3) (Bc = B or 1)."""
        centred = points - features.centroid[:, None, :]
        return centred @ rotation, None if normals is None else normals @ rotation

    def stage3_frame(self, rotation: torch.Tensor | None, n: int) -> torch.Tensor:
        """(n, 3, 3) the frame the VN stage 3 attends in: each sample's wrist rotation."""
        return rotation

    def shape_condition(self, features: Sim3Features) -> tuple[torch.Tensor, torch.Tensor]:
        """Stage 3's FiLM inputs (Theta_i (B, C), Theta_s (B,)); zeros and 1 m when ``condition_shape`` is off."""
        if self.config.condition_shape:
            return features.invariant, features.scale
        return torch.zeros_like(features.invariant), torch.ones_like(features.scale)

    # ------------------------------------------------------------------ pose vectors
    def pose_vector(self, grasp_rotation: torch.Tensor, translation: torch.Tensor, joints: torch.Tensor,
                    centroid: torch.Tensor) -> torch.Tensor:
        """(B, P) unnormalised h: (t_hat, theta) with t_hat = R^T (t - c)."""
        t_hat = ((translation - centroid)[:, None, :] @ grasp_rotation)[:, 0]  # R^T (t - c)
        return torch.cat([t_hat, joints], dim=-1)

    def split_pose(self, h: torch.Tensor, rotation: torch.Tensor | None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(rotation, canonical translation, joints) of an unnormalised h (the rotation is given)."""
        return rotation, h[:, :3], h[:, 3:]

    def object_translation(self, rotation: torch.Tensor, t_hat: torch.Tensor, centroid: torch.Tensor) -> torch.Tensor:
        """(B, 3) wrist positions in the object frame from canonical ones: ``c + R t_hat``."""
        return centroid + (rotation @ t_hat[:, :, None])[:, :, 0]

    def hand_rotation(self, rotation: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """(B, 3, 3) the wrist rotation of poses ``h`` in the frame of the cloud stage 3 sees:
        the canonical frame, where the wrist is R = I."""
        return torch.eye(3, dtype=h.dtype).expand(h.shape[0], 3, 3)

    # ------------------------------------------------------------------ losses
    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss of a :func:`~equigrasp.data.dataset.collate_grasps` batch (plus the
        trainer's ``generator``, ``step`` and ``stage``, and optionally ``features``: the
        :class:`Sim3Features` of the batch's clouds from a frozen encoder)."""
        stage = batch.get("stage", "joint")
        require(stage in STAGES, f"stage must be one of {STAGES}, got {stage!r}")
        require(stage in self.stages, f"{type(self).__name__} has no {stage} stage")
        generator = batch["generator"]
        points, normals, grasp = batch["points"].float(), batch["normals"].float(), batch["grasp"]
        require(grasp.hand == self.config.hand, f"batch grasps are for {grasp.hand!r}, the model for {self.config.hand!r}")
        features = batch.get("features")  # precomputed by a frozen encoder's cache, else computed here
        features = self.features(points) if features is None else features
        R, t, q = grasp.rotation.float(), grasp.translation.float(), grasp.joints.float()
        total, logs = points.new_zeros(()), {}
        if stage in ("rotation", "joint") and self.ipdf is not None:
            d = self.directions(features, points)
            nll = self.ipdf.loss(self.xi(features, d), None, R, generator=generator)
            total = total + self.config.weight_rotation * nll
            logs["loss/rotation_nll"] = float(nll.detach())
            if self.direction_head is not None:
                # 1 - |cos| to the wrist axes (sign-free, PointSO's eq. 11): rows of R^T are R's columns
                direction = (1 - (d * R.transpose(1, 2)).sum(-1).abs()).mean()
                total = total + self.config.weight_directions * direction
                logs["loss/directions"] = float(direction.detach())
        if stage in ("pose", "joint"):
            step = batch.get("step") if stage == "pose" else None  # joint tuning: full physics weight
            pose_loss, pose_logs = self._pose_loss(points, normals, features, R, t, q, generator, step)
            total = total + pose_loss
            logs.update(pose_logs)
        return total, logs

    def _pose_loss(self, points, normals, features, R, t, q, generator, step):
        cfg = self.config
        sub = torch.randperm(points.shape[1], generator=generator)[:cfg.denoiser_points]
        cloud, cloud_normals = self.canonical(points[:, sub], normals[:, sub], features, R)
        h0 = self.normalizer.normalize(self.pose_vector(R, t, q, features.centroid))
        timesteps = cfg.schedule.sample_timesteps(h0.shape[0], generator)
        noise = torch.randn(h0.shape, generator=generator)
        h_t = cfg.schedule.add_noise(h0, noise, timesteps)
        context = self.local_context(h_t, R, cloud, cloud_normals)
        if cfg.stage3 == "vn":
            centred = points[:, sub] - features.centroid[:, None, :]
            out = self.denoiser(h_t, timesteps, self.denoiser.encode_points(centred), self.stage3_frame(R, R.shape[0]),
                                *self.shape_condition(features), context)
        else:
            out = self.denoiser(h_t, timesteps, cloud, *self.shape_condition(features), context=context)
        # L1 (Table 7) on what the network predicts: the noise (the paper's), h_0 or v
        noise_loss = (out - cfg.schedule.target(cfg.prediction, h0, noise, timesteps)).abs().mean()
        x0 = cfg.schedule.to_eps_x0(cfg.prediction, out, h_t, timesteps)[1]
        contact, penetration = self.physics_terms(x0, R, cloud, cloud_normals)
        # appendix B.2.3: physics weights ramp 0 -> 1 over stage 3's first physics_ramp_steps steps
        ramp = 1.0 if step is None else min(1.0, float(step) / cfg.physics_ramp_steps)
        loss = (cfg.weight_noise * noise_loss + ramp * (cfg.weight_contact * contact.mean()
                                                         + cfg.weight_penetration * penetration.mean()))
        return loss, {"loss/noise": float(noise_loss.detach()), "loss/contact": float(contact.mean().detach()),
                      "loss/penetration": float(penetration.mean().detach()), "physics_weight": ramp}

    def physics_terms(self, h: torch.Tensor, rotation: torch.Tensor | None, cloud: torch.Tensor,
                      cloud_normals: torch.Tensor, *, smooth: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) L_c and L_p (appendix eqs. 15-17) of normalised poses ``h`` against the cloud in
        the same frame as the poses (canonical; centred for the coupled baseline).

        ``smooth``: L_p as the mean depth over the hand points instead of the deepest point's
        (guidance: every penetrating point is pushed out, not only the deepest, which makes
        gradient steps on it converge)."""
        pads, surface = self._hand_points(h, rotation)
        contact = contact_encouragement_loss(pads, cloud, threshold=self.config.contact_threshold)
        if smooth:
            penetration = torch.relu(-normal_signed_distance(surface, cloud, cloud_normals)).mean(-1)
        else:
            penetration = normal_signed_penetration_loss(surface, cloud, cloud_normals, reduce=False)
        return contact, penetration

    def _hand_points(self, h: torch.Tensor, rotation: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The contact candidates (B, C, 3) and the ``hand_points`` surface points (B, H, 3) of
        normalised poses ``h``, in the frame stage 3 sees the cloud in."""
        R, t, q = self.split_pose(self.normalizer.unnormalize(h), rotation)
        hand = self.hand.pose(self.hand_rotation(R, h), t, q)
        return hand.contact_candidates()[0], hand.surface_points()[:, self.hand_point_index]

    def local_context(self, h: torch.Tensor, rotation: torch.Tensor | None, cloud: torch.Tensor,
                      normals: torch.Tensor | None) -> torch.Tensor | None:
        """(B, context_dim) what ``local_geometry`` shows stage 3 of the cloud ``(B|1, N, 3)`` and
        its unit outward ``normals`` (same shape; the frame of the poses) around the hand at the
        normalised poses ``h`` (B, P): per contact candidate and hand point, the offset to its
        nearest cloud point and its signed distance along that point's normal (> 0 outside: the
        distance to the surface's tangent plane, finer than the points' spacing), in LOCAL_UNIT,
        clipped to LOCAL_CLIP. None without ``local_geometry``. Frame-free: the same for the
        object and the hand moved together, as everything stage 3 sees."""
        if not self.config.local_geometry:
            return None
        require(normals is not None, "local_geometry needs the cloud's normals")
        with torch.no_grad():
            pads, surface = self._hand_points(h, rotation)
            hand = torch.cat([pads, surface], dim=1)  # (B, C + H, 3)
            _, nearest, nearest_normals = nearest_object_points(hand, cloud.to(hand.dtype), normals.to(hand.dtype))
            offset = nearest - hand
            signed = -(offset * nearest_normals).sum(-1, keepdim=True)
            local = torch.cat([offset, signed], dim=-1) / LOCAL_UNIT
            return local.clamp(-LOCAL_CLIP, LOCAL_CLIP).flatten(1)

    # ------------------------------------------------------------------ sampling
    def make_sampler(self, name: str | None = None, steps: int | None = None, order: int | None = None):
        """A fresh reverse-process solver of the sampler registry (:func:`~equigrasp.models.diffusion.make_sampler`;
        default: the config's), ``set_timesteps`` done."""
        cfg = self.config
        name = cfg.sampler if name is None else name
        steps = cfg.sampler_steps if steps is None else steps
        order = cfg.sampler_order if order is None else order
        require(isinstance(steps, int) and 1 <= steps <= cfg.schedule.num_train_timesteps,
                f"steps must be an integer in [1, {cfg.schedule.num_train_timesteps}], got {steps!r}")
        return make_sampler(name, cfg.schedule, steps, timestep_spacing=cfg.timestep_spacing, order=order)

    @torch.no_grad()
    def sample(self, cloud: torch.Tensor, n: int, *, generator: torch.Generator | None = None,
               sampler: str | None = None, steps: int | None = None,
               rotation: torch.Tensor | None = None, translation: torch.Tensor | None = None) -> Grasp:
        """``n`` grasps for ``cloud`` ((N, 3) or (N, 6) with normals, object frame, m).

        ``rotation``: (n, 3, 3) wrist rotations (object frame) to use instead of the IPDF's:
        stage 3 alone then places the hand and its fingers (the diagnostic "oracle rotation",
        or wrist orientations a user prescribes).
        ``translation``: (n, 3) wrist positions (object frame) to keep, with ``rotation``: stage 3
        then only closes the fingers (inpainting of the translation, :func:`sample_loop`'s ``known``).

        Draws, in order, from ``generator`` (default: seed 0): a subset of ``num_points`` points if
        the cloud has more, the IPDF's n wrist rotations (unless given), the stage-3 point
        subset, the initial noise (and the sampler's noise, for DDPM)."""
        cfg = self.config
        cloud = check_cloud(cloud, "GeoDexGrasp.sample").float()
        require(isinstance(n, int) and n >= 1, f"n must be a positive integer, got {n!r}")
        if rotation is not None:
            require(isinstance(rotation, torch.Tensor) and tuple(rotation.shape) == (n, 3, 3),
                    f"rotation must be a ({n}, 3, 3) tensor, got {tuple(getattr(rotation, 'shape', ()))}")
            rotation = rotation.float()
            err, det = orthonormality(rotation)
            require(bool(torch.isfinite(rotation).all()) and float(err.max()) < 1e-4 and bool((det > 0).all()),
                    "rotation must hold rotation matrices (R^T R = I, det +1); use equigrasp.geometry.so3.project_to_so3")
        if translation is not None:
            require(rotation is not None, "a given translation needs the given rotation too")
            require(isinstance(translation, torch.Tensor) and tuple(translation.shape) == (n, 3)
                    and bool(torch.isfinite(translation).all()),
                    f"translation must be a finite ({n}, 3) tensor, got {tuple(getattr(translation, 'shape', ()))}")
        require(cloud.shape[1] == 6 or cfg.guidance_scale == 0,
                "physics guidance needs normals: give an (N, 6) cloud or set guidance_scale 0")
        generator = torch.Generator().manual_seed(0) if generator is None else generator
        self.eval()
        if cloud.shape[1] == 6:
            norms = cloud[:, 3:].norm(dim=1)
            require(bool(((norms - 1).abs() < 1e-3).all()),
                    "the cloud's normals (columns 3-5) must be unit vectors; normalise them or give (N, 3) points")
        if cloud.shape[0] > cfg.num_points:  # the encoder's cost grows with N; a random subset (equivariant)
            cloud = cloud[torch.randperm(cloud.shape[0], generator=generator)[:cfg.num_points]]
        if cfg.local_geometry and cloud.shape[1] == 3:  # it reads the surface's normals: estimate them
            cloud = torch.cat([cloud, estimate_normals(cloud)], dim=1)
        points = cloud[None, :, :3]
        features = self.features(points)
        if rotation is None:
            rotation = self.sample_rotations(features, points, n, generator)
        sub = torch.randperm(points.shape[1], generator=generator)[:cfg.denoiser_points]
        normals = cloud[None, sub, 3:] if cloud.shape[1] == 6 else None
        canon, canon_normals = self.sample_clouds(points[:, sub], normals, features, rotation)
        shape, scale = self.shape_condition(features)
        if cfg.stage3 == "vn":  # tokens of the centred cloud, once; each sample attends in its own frame
            tokens = self.denoiser.encode_points(points[:, sub] - features.centroid[:, None, :])
            frame = self.stage3_frame(rotation, n)

            def network(h, t):
                return self.denoiser(h, t, tokens, frame, shape, scale,
                                     self.local_context(h, rotation, canon, canon_normals))
        else:
            tokens, _ = self.denoiser.encode_points(canon)

            def network(h, t):
                return self.denoiser(h, t, tokens=tokens, shape=shape, scale=scale,
                                     context=self.local_context(h, rotation, canon, canon_normals))

        def model_fn(h, t, _):  # the samplers take the noise estimate, whatever the network predicts
            return cfg.schedule.to_eps_x0(cfg.prediction, network(h, t), h, t)[0]

        guidance = None
        if cfg.guidance_scale > 0:
            def guidance(x0, t):
                return self.guidance_gradient(x0, rotation, canon.expand(n, -1, -1), canon_normals.expand(n, -1, -1))

        known = None
        if translation is not None:  # its normalised canonical part, R^T (t - c), is held fixed
            pose = self.pose_vector(rotation, translation.float(), torch.zeros(n, cfg.dof), features.centroid)
            mask = torch.zeros(cfg.pose_dim, dtype=torch.bool)
            mask[:3] = True
            known = (mask, self.normalizer.normalize(pose))
        h = sample_loop(model_fn, self.make_sampler(sampler, steps), (n, cfg.pose_dim), generator, guidance=guidance,
                        guidance_scale=cfg.guidance_scale, known=known)
        R, t_hat, q = self.split_pose(self.normalizer.unnormalize(h), rotation)
        q = torch.minimum(torch.maximum(q, self.joint_limits[:, 0]), self.joint_limits[:, 1])
        t = self.object_translation(R, t_hat, features.centroid)
        return Grasp(cfg.hand, R, t, q, tuple(self.hand.joint_names))

    def sample_rotations(self, features: Sim3Features, points: torch.Tensor, n: int,
                         generator: torch.Generator) -> torch.Tensor:
        """(n, 3, 3) wrist rotations drawn from the IPDF for the cloud ``points (1, N, 3)``."""
        xi = self.xi(features, self.directions(features, points))
        return self.ipdf.sample(xi, None, n, generator=generator)[0]

    def sample_clouds(self, points: torch.Tensor, normals: torch.Tensor | None, features: Sim3Features,
                      rotation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """What stage 3 sees while sampling: one canonical cloud per sampled rotation."""
        return self.canonical(points, normals, features, rotation)

    def guidance_gradient(self, h: torch.Tensor, rotation: torch.Tensor | None, cloud: torch.Tensor,
                          cloud_normals: torch.Tensor) -> torch.Tensor:
        """(B, P): ``x0 - guidance_gradient`` is a unit gradient step on L_c + L_p' (smooth) in data
        units (m, rad), expressed in normalised coordinates: d cost / d data = g / std, and a
        data step delta moves the normalised pose by delta / std, so the step is g / std^2."""
        with torch.enable_grad():
            h = h.detach().requires_grad_(True)
            contact, penetration = self.physics_terms(h, rotation, cloud, cloud_normals, smooth=True)
            grad = torch.autograd.grad((contact + penetration).sum(), h)[0]
        return grad / self.normalizer.std.to(grad) ** 2

    # ------------------------------------------------------------------ fitting and files
    @torch.no_grad()
    def fit_normalizer_on(self, dataset) -> None:
        """Fit the pose normaliser on every item of a :class:`GraspDataset` (one item at a time)."""
        require(len(dataset) >= 2, "fitting the pose normaliser needs at least 2 training grasps")
        rows = []
        for i in range(len(dataset)):
            item = dataset[i]
            grasp = item["grasp"]
            rows.append(self.pose_vector(grasp.rotation.float(), grasp.translation.float(), grasp.joints.float(),
                                         item["points"].float().mean(0, keepdim=True)))
        self.normalizer.fit(torch.cat(rows))

    @torch.no_grad()
    def fit_normalizer(self, points: torch.Tensor, grasp: Grasp) -> None:
        """Fit the pose normaliser on training grasps with their clouds' centroids
        (``points (M, N, 3)`` the cloud of each grasp, item frame)."""
        centroid = points.float().mean(1)
        h = self.pose_vector(grasp.rotation.float(), grasp.translation.float(), grasp.joints.float(), centroid)
        self.normalizer.fit(h)

    def stage_parameters(self, stage: str, train_encoder: bool = False) -> list[torch.nn.Parameter]:
        """What a stage optimises (the encoder only when ``train_encoder``; frozen when pre-trained)."""
        require(stage in STAGES, f"stage must be one of {STAGES}, got {stage!r}")
        modules = []
        if stage in ("rotation", "joint") and self.ipdf is not None:
            modules += [self.ipdf] + ([self.direction_head] if self.direction_head is not None else [])
        if stage in ("pose", "joint"):
            modules.append(self.denoiser)
        if train_encoder:
            modules.append(self.encoder)
        return [p for m in modules for p in m.parameters()]

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().contiguous().clone() for k, v in self.state_dict().items()}
        with atomic_path(directory / WEIGHTS_FILE) as tmp:
            save_file(state, str(tmp), metadata={"method": self.method})
        with atomic_write(directory / CONFIG_FILE, "w") as f:
            json.dump({"method": self.method, "config": self.config.to_dict()}, f, indent=2)
        return directory

    @classmethod
    def saved_by_this(cls, saved: dict) -> bool:
        """Whether a saved ``config.json`` document is one of this class's."""
        return saved.get("method") == cls.method

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> GeoDexGrasp:
        """Rebuild exactly what :meth:`save_pretrained` wrote."""
        directory = Path(directory)
        path = directory / CONFIG_FILE
        require(path.is_file(), f"{directory} has no {CONFIG_FILE}; save a model there with save_pretrained")
        try:
            saved = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{path} is not valid JSON ({exc})") from None
        require(isinstance(saved, dict) and isinstance(saved.get("config"), dict) and cls.saved_by_this(saved),
                f"{path} is not a {cls.__name__} config (it needs \"method\": \"{cls.method}\" and a \"config\" object)")
        model = cls(cls.config_class.from_dict(saved["config"]))
        try:
            state = load_file(str(directory / WEIGHTS_FILE))
            model.load_state_dict(state)
        except Exception as exc:  # noqa: BLE001 - any unreadable or mismatched weights file
            raise InvalidInputError(f"cannot load {directory / WEIGHTS_FILE}: {type(exc).__name__}: {exc}") from None
        return model.eval()
