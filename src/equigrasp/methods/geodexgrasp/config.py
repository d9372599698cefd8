"""GeoDexGrasp's settings: one frozen dataclass, its JSON form is the saved config.

Defaults follow the paper's appendix (Tables 4, 6, 7). The sub-networks' own configs are built
from it (:attr:`GeoDexGraspConfig.ipdf_config`, :attr:`~GeoDexGraspConfig.denoiser_config`):
what they derive from the rest (vector counts, pose size) is not stored twice.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

from equigrasp.errors import require, require_int
from equigrasp.models.denoiser import DenoiserConfig
from equigrasp.models.diffusion import sampler_names
from equigrasp.models.diffusion.schedule import PREDICTIONS, TIMESTEP_SPACINGS, NoiseSchedule
from equigrasp.models.ipdf import IPDFConfig
from equigrasp.models.point_encoder import PointEncoderConfig
from equigrasp.models.sim3 import Sim3EncoderConfig
from equigrasp.models.vn_denoiser import VNDenoiserConfig

STAGE3 = ("points", "vn")
DIRECTIONS = ("learned", "external", "none")
NUM_DIRECTIONS = 3  # Theta_d: three interaction directions (appendix eq. 14)
LOCAL_FEATURES = 4  # local_geometry: per hand point, the offset to its nearest cloud point (3) and its length
LOCAL_UNIT = 0.02  # m: local_geometry's offsets are in units of 2 cm (1 mm reads as 0.05) ...
LOCAL_CLIP = 3.0  # ... clipped to +-3 units (6 cm): beyond that the hand is far from the object


def _default_denoiser() -> dict:
    return {"width": 128, "heads": 4, "layers": 3, "pose_tokens": 2,
            "encoder": {"num_tokens": 64, "k": 16, "width": 64, "layers": 1, "heads": 4, "coord_scale": 10.0}}


@dataclass(frozen=True)
class GeoDexGraspConfig:
    """Everything that defines a GeoDexGrasp model (constructor argument = saved config).

    Args:
        hand: registered hand whose grasps it generates.
        num_points: points of the cloud the SIM(3) encoder sees (Table 7: 2048).
        denoiser_points: the random subset of it that stage 3 sees (drawn once per cloud from the
            generator), canonicalised by each sampled wrist rotation.
        directions: Theta_d: "learned" (three VN directions trained on the grasps' wrist axes),
            "external" (a PointSO-style model attached at run time, :mod:`equigrasp.models.directions`)
            or "none".
        encoder: the SIM(3) encoder (Table 4).
        ipdf: :class:`IPDFConfig` fields other than ``num_vectors`` / ``invariant_dim``.
        stage3: the stage-3 network: "points" (the paper's: point tokens of each canonical cloud,
            :class:`~equigrasp.models.denoiser.PoseDenoiser`) or "vn" (equivariant tokens encoded
            once per cloud and attended to in each sample's frame,
            :class:`~equigrasp.models.vn_denoiser.VNPoseDenoiser`: the same inputs, far cheaper
            to sample).
        denoiser: the stage-3 config's fields other than ``pose_dim`` / ``cond_dim``
            (:class:`DenoiserConfig` or :class:`VNDenoiserConfig`); None: that network's defaults.
        schedule: the DDPM noise schedule (Table 7: linear, T = 100, which ends at abar_T = 0.60,
            far from noise; docs/methods/geodexgrasp.md says what measured better).
        prediction: what stage 3 outputs and is trained on (L1): "epsilon" (the paper's),
            "sample" (h_0) or "v_prediction" (v = alpha eps - sigma h_0).
        sampler, sampler_steps, sampler_order: the reverse-process solver (Table 7: DPM-Solver++,
            10 steps, order 1).
        timestep_spacing: the sampler's timesteps, "leading" (k T / n, the paper's: 10 of 100
            steps start at t = 90) or "trailing" (they start at T - 1, where the chain is noise).
        weight_rotation, weight_directions: stage-2 loss weights.
        weight_noise, weight_contact, weight_penetration: stage-3 loss weights (eq. 18, L1 noise
            loss); in the pose stage the physics weights ramp linearly from 0 to theirs over its
            first ``physics_ramp_steps`` steps (keep it below the stage's steps); joint tuning
            uses them in full.
        contact_threshold: d_threshold of L_c (m).
        guidance_scale: physics guidance at sampling: before each solver step the predicted clean
            pose moves by ``-guidance_scale * grad(L_c + L_p')``, a gradient step in data units
            (m and rad), with L_p' the mean penetration depth over the hand points (m): 0.01
            moves a hand that penetrates everywhere ~1 cm a step. 0 turns it off.
        hand_points: hand surface points used by L_p (a fixed, evenly spaced subset).
        local_geometry: stage 3 also reads where the cloud is around the hand it is denoising: at
            the noisy pose ``h_t``, for each hand contact candidate and each of the ``hand_points``,
            the offset to its nearest cloud point and that distance (canonical frame, in units of
            :data:`LOCAL_UNIT`, clipped to :data:`LOCAL_CLIP`). False (the paper's): it sees the
            cloud only through attention from the pose tokens.
        condition_rotation: the IPDF sees the pose features {Theta_e, Theta_d} (the method). False
            (ablation rows b of the paper's Table 3): it sees fixed vectors instead, so it learns
            one object-independent wrist density in the object frame; needs ``directions="none"``.
        condition_shape: stage 3 is FiLM-conditioned on Theta_i and Theta_s (the method). False
            (ablation rows b, c): FiLM gets Theta_i = 0 and Theta_s = 1 m, i.e. no shape or size.
        seed: weight initialisation.
    """

    hand: str = "shadow"
    num_points: int = 2048
    denoiser_points: int = 512
    directions: str = "learned"
    encoder: Sim3EncoderConfig = field(default_factory=Sim3EncoderConfig)
    ipdf: dict = field(default_factory=dict)
    stage3: str = "points"
    denoiser: dict | None = None
    schedule: NoiseSchedule = field(default_factory=NoiseSchedule)
    prediction: str = "epsilon"
    sampler: str = "dpmsolver++"
    sampler_steps: int = 10
    sampler_order: int = 1
    timestep_spacing: str = "leading"
    weight_rotation: float = 1.0
    weight_directions: float = 1.0
    weight_noise: float = 1.0
    weight_contact: float = 1.0
    weight_penetration: float = 1.0
    physics_ramp_steps: int = 500
    contact_threshold: float = 0.02
    guidance_scale: float = 0.0
    hand_points: int = 512
    local_geometry: bool = False
    condition_rotation: bool = True
    condition_shape: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            object.__setattr__(self, "encoder", Sim3EncoderConfig(**self.encoder))
        if isinstance(self.schedule, dict):
            object.__setattr__(self, "schedule", NoiseSchedule(**self.schedule))
        from equigrasp.hands import hand_names

        require(self.hand in hand_names(), f"unknown hand {self.hand!r}; hands: {', '.join(hand_names())}")
        require(self.sampler in sampler_names(), f"sampler must be one of {sampler_names()}, got {self.sampler!r}")
        require(self.stage3 in STAGE3, f"stage3 must be one of {STAGE3}, got {self.stage3!r}")
        require(self.directions in DIRECTIONS, f"directions must be one of {DIRECTIONS}, got {self.directions!r}")
        require(self.sampler_order in (1, 2), f"sampler_order must be 1 or 2, got {self.sampler_order!r}")
        require(self.prediction in PREDICTIONS, f"prediction must be one of {PREDICTIONS}, got {self.prediction!r}")
        require(self.timestep_spacing in TIMESTEP_SPACINGS,
                f"timestep_spacing must be one of {TIMESTEP_SPACINGS}, got {self.timestep_spacing!r}")
        for name in ("num_points", "denoiser_points", "sampler_steps", "physics_ramp_steps", "hand_points"):
            require_int(getattr(self, name), name)
        require(self.denoiser_points <= self.num_points,
                f"denoiser_points ({self.denoiser_points}) must not exceed num_points ({self.num_points})")
        require(self.sampler_steps <= self.schedule.num_train_timesteps,
                f"sampler_steps ({self.sampler_steps}) must not exceed the schedule's "
                f"{self.schedule.num_train_timesteps} training steps")
        for name in ("weight_rotation", "weight_directions", "weight_noise", "weight_contact",
                     "weight_penetration", "guidance_scale"):
            require(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("condition_rotation", "condition_shape", "local_geometry"):
            require(isinstance(getattr(self, name), bool), f"{name} must be true or false, got {getattr(self, name)!r}")
        require(self.condition_rotation or self.directions == "none",
                "condition_rotation=False ignores the directions: set directions='none'")
        require(self.contact_threshold > 0, f"contact_threshold must be > 0 m, got {self.contact_threshold}")
        for key in ("num_vectors", "invariant_dim"):
            require(key not in self.ipdf, f"ipdf.{key} is derived from the encoder; leave it out")
        for key in ("pose_dim", "cond_dim", "context_dim"):
            require(key not in (self.denoiser or {}), f"denoiser.{key} is derived from the hand and encoder; leave it out")
        self.ipdf_config, self.denoiser_config  # noqa: B018 - build them now: bad fields fail here

    @property
    def dof(self) -> int:
        """K, the hand's joints."""
        from equigrasp.hands import get_hand

        return get_hand(self.hand).dof

    @property
    def pose_dim(self) -> int:
        """Size of the diffused vector: 3 + K (canonical translation and joints)."""
        return 3 + self.dof

    @property
    def context_dim(self) -> int:
        """Stage 3's per-sample context size: LOCAL_FEATURES per contact candidate and hand point
        with ``local_geometry``, else 0."""
        if not self.local_geometry:
            return 0
        from equigrasp.hands import get_hand

        return LOCAL_FEATURES * (int(get_hand(self.hand).contact_link_index.shape[0]) + self.hand_points)

    @property
    def num_vectors(self) -> int:
        """Rows of xi's equivariant part: Theta_e's channels (+ Theta_d's three directions)."""
        return self.encoder.dim + (0 if self.directions == "none" else NUM_DIRECTIONS)

    @property
    def ipdf_config(self) -> IPDFConfig:
        return IPDFConfig(num_vectors=self.num_vectors, invariant_dim=0, **self.ipdf)

    @property
    def denoiser_config(self) -> DenoiserConfig | VNDenoiserConfig:
        if self.stage3 == "vn":
            return VNDenoiserConfig(pose_dim=self.pose_dim, cond_dim=self.encoder.dim, context_dim=self.context_dim,
                                    **(self.denoiser or {}))
        fields = _default_denoiser() if self.denoiser is None else dict(self.denoiser)
        if isinstance(fields.get("encoder"), dict):
            fields["encoder"] = PointEncoderConfig(**fields["encoder"])
        return DenoiserConfig(pose_dim=self.pose_dim, cond_dim=self.encoder.dim, context_dim=self.context_dim, **fields)

    coupled: ClassVar[bool] = False  # the coupled baseline's config (a subclass) says True
    label: ClassVar[str] = "GeoDexGrasp"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; :meth:`from_dict` rebuilds an equal config."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GeoDexGraspConfig:
        """The config of a dict of fields (a saved one, or a ``--config`` file). ``coupled``, a field
        before the coupled baseline had its own method, is read as that method's marker: false is
        dropped, true refused here (:mod:`equigrasp.methods.coupled` reads those configs)."""
        data = dict(data)
        if data.pop("coupled", False):
            require(cls.coupled, "this is a config of the coupled baseline (coupled: true), which is its own method "
                                 "now: `equigrasp train coupled`, equigrasp.methods.coupled.CoupledDiffusion")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        require(not unknown, f"unknown {cls.label} config fields {unknown}; known: {sorted(known)}")
        return cls(**data)

    def replace(self, **changes) -> GeoDexGraspConfig:
        return dataclasses.replace(self, **changes)
