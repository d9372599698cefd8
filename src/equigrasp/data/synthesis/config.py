"""Configuration of DexGraspNet-style synthesis: energy weights, annealing schedule, initialisation.

Defaults are DexGraspNet's (REFERENCE.md "DexGraspNet synthesis energy"):
``E = E_fc + 100 E_dis + 100 E_pen + 10 E_spen + 1 E_joints``; RMSProp, step 0.005, simulated
annealing from T0 = 18, x0.95 every 30 steps, contact resampling p = 0.5, 6000 iterations,
500 grasps per object, 4 contacts, 2000 FPS object points. Fields not in REFERENCE.md
(RMSProp ``mu``, step-size decay period, initial distances and jitter) are named as such below.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from equigrasp.errors import InvalidInputError, require_int

ROTATION_REPRESENTATIONS = ("rot6d", "axis_angle")
SELF_PENETRATION_TERMS = ("primitive", "keypoint")


@dataclass(frozen=True)
class SynthesisConfig:
    """All knobs of one synthesis run (validated on construction).

    Energy (weights multiply the named terms of :mod:`equigrasp.data.synthesis.energy`):
        weight_fc, weight_dis, weight_pen, weight_spen, weight_joints.
        num_contacts: contact points chosen per grasp from the hand's contact candidates (4).
        num_object_points: FPS object surface points for ``E_pen`` (2000).
        self_penetration: ``"primitive"`` (exact primitive SDFs between links that may collide,
            :func:`equigrasp.physics.self_penetration_energy`) or ``"keypoint"`` (DexGraspNet's
            hinge on pairwise distances, here over the posed origins of the contact links and
            the fingertips, :func:`equigrasp.physics.keypoint_self_penetration`).
        spen_threshold: keypoint hinge distance (m, DexGraspNet 0.02).

    Optimisation:
        batch_size (500), iterations (6000), step_size (0.005), step_size_period (DexGraspNet's
        default 50: the step size is multiplied by ``temperature_decay`` every that many steps),
        rmsprop_mu (DexGraspNet 0.98: weight of the NEW squared gradient in its moving average),
        starting_temperature (18), temperature_decay (0.95), annealing_period (30),
        switch_probability (0.5: each contact index is redrawn with this probability per step),
        rotation: ``"rot6d"`` or ``"axis_angle"``, the optimised rotation coordinates (both map
        exactly onto SO(3)).

    Initialisation (:mod:`equigrasp.data.synthesis.init`):
        distance_lower, distance_upper: palm centre to the convex-hull point along its outward
            normal (m; ours: DexGraspNet's 0.2-0.3 are root-to-hull in its own units).
        cone_angle: the palm axis is tilted off the inward hull normal by up to this (rad, pi/6).
        joint_jitter: joint noise std as a fraction of each joint's range (DexGraspNet 0.1).

    Shortcuts (issue 16; each off by default, and a config that leaves them off records exactly
    what it did before they existed, :meth:`record`):
        first_step: start the schedule at this step (temperature and step size as there), so a
            run from given starts (:mod:`equigrasp.data.synthesis.flywheel`) takes
            ``iterations - first_step`` steps (0).
        prune_steps, prune_keep: early rejection. At each of these steps (increasing, inside
            ``(first_step, iterations)``) only the ``ceil(prune_keep * B)`` candidates of lowest
            energy go on, so the later steps cost less ((), 1.0).
        judge_below: the pipeline judges (and stores) only candidates whose final energy is at most
            this (None: every candidate).
        start_rotation_jitter (rad), start_translation_jitter (m), start_joint_jitter (fraction of
            each joint's range): Gaussian noise added to flywheel starts (0.02, 0.002, 0.02).
    """

    weight_fc: float = 1.0
    weight_dis: float = 100.0
    weight_pen: float = 100.0
    weight_spen: float = 10.0
    weight_joints: float = 1.0
    num_contacts: int = 4
    num_object_points: int = 2000
    self_penetration: str = "primitive"
    spen_threshold: float = 0.02
    batch_size: int = 500
    iterations: int = 6000
    step_size: float = 0.005
    step_size_period: int = 50
    rmsprop_mu: float = 0.98
    starting_temperature: float = 18.0
    temperature_decay: float = 0.95
    annealing_period: int = 30
    switch_probability: float = 0.5
    rotation: str = "rot6d"
    distance_lower: float = 0.04
    distance_upper: float = 0.07
    cone_angle: float = math.pi / 6
    joint_jitter: float = 0.1
    first_step: int = 0
    prune_steps: tuple[int, ...] = ()
    prune_keep: float = 1.0
    judge_below: float | None = None
    start_rotation_jitter: float = 0.02
    start_translation_jitter: float = 0.002
    start_joint_jitter: float = 0.02

    def __post_init__(self) -> None:
        object.__setattr__(self, "prune_steps", tuple(self.prune_steps))  # a list from JSON
        for name in ("weight_fc", "weight_dis", "weight_pen", "weight_spen", "weight_joints",
                     "spen_threshold", "distance_lower", "cone_angle", "joint_jitter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise InvalidInputError(f"SynthesisConfig.{name} must be a finite number >= 0, got {value!r}")
        for name in ("step_size", "starting_temperature"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise InvalidInputError(f"SynthesisConfig.{name} must be a finite number > 0, got {value!r}")
        for name in ("num_contacts", "num_object_points", "batch_size", "iterations", "step_size_period",
                     "annealing_period"):
            require_int(getattr(self, name), f"SynthesisConfig.{name}")
        if not 0.0 < self.temperature_decay <= 1.0:
            raise InvalidInputError(f"SynthesisConfig.temperature_decay must be in (0, 1], got {self.temperature_decay!r}")
        if not math.isfinite(self.distance_upper):
            raise InvalidInputError(f"SynthesisConfig.distance_upper must be finite (m), got {self.distance_upper!r}")
        for name in ("rmsprop_mu", "temperature_decay", "switch_probability"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise InvalidInputError(f"SynthesisConfig.{name} must be in [0, 1], got {value!r}")
        if self.rotation not in ROTATION_REPRESENTATIONS:
            raise InvalidInputError(f"SynthesisConfig.rotation must be one of {ROTATION_REPRESENTATIONS}, "
                                    f"got {self.rotation!r}")
        if self.self_penetration not in SELF_PENETRATION_TERMS:
            raise InvalidInputError(f"SynthesisConfig.self_penetration must be one of {SELF_PENETRATION_TERMS}, "
                                    f"got {self.self_penetration!r}")
        if not self.distance_upper >= self.distance_lower:
            raise InvalidInputError(f"SynthesisConfig needs distance_upper >= distance_lower, got "
                                    f"{self.distance_upper!r} < {self.distance_lower!r}")
        if self.cone_angle > math.pi:
            raise InvalidInputError(f"SynthesisConfig.cone_angle must be in [0, pi] rad, got {self.cone_angle!r}")
        self._check_shortcuts()

    def _check_shortcuts(self) -> None:
        for name in ("start_rotation_jitter", "start_translation_jitter", "start_joint_jitter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise InvalidInputError(f"SynthesisConfig.{name} must be a finite number >= 0, got {value!r}")
        require_int(self.first_step, "SynthesisConfig.first_step", 0)
        if not self.first_step < self.iterations:
            raise InvalidInputError(f"SynthesisConfig.first_step must be an integer in [0, iterations="
                                    f"{self.iterations}), got {self.first_step!r}")
        steps = self.prune_steps
        if any(not isinstance(k, int) or isinstance(k, bool) for k in steps) or list(steps) != sorted(set(steps)) \
                or (steps and not self.first_step < steps[0] <= steps[-1] < self.iterations):
            raise InvalidInputError(f"SynthesisConfig.prune_steps must be increasing integer steps inside (first_step="
                                    f"{self.first_step}, iterations={self.iterations}), got {list(steps)!r}")
        if isinstance(self.prune_keep, bool) or not isinstance(self.prune_keep, (int, float)) or \
                not 0.0 < self.prune_keep <= 1.0:
            raise InvalidInputError(f"SynthesisConfig.prune_keep must be in (0, 1], got {self.prune_keep!r}")
        if bool(steps) != (self.prune_keep < 1.0):
            raise InvalidInputError("SynthesisConfig needs prune_steps and prune_keep < 1 together (got prune_steps="
                                    f"{list(steps)!r}, prune_keep={self.prune_keep!r}): one without the other prunes nothing")
        below = self.judge_below
        if below is not None and (isinstance(below, bool) or not isinstance(below, (int, float)) or
                                  not math.isfinite(below)):
            raise InvalidInputError(f"SynthesisConfig.judge_below must be a finite energy or None, got {below!r}")

    def record(self) -> dict:
        """The config as a JSON-ready dict for shard and index attrs: every field, except the
        shortcuts (:data:`SHORTCUT_FIELDS`) left at their defaults, so a config without them
        records what it recorded before they existed (and resumes datasets built then)."""
        out = asdict(self)
        for name in SHORTCUT_FIELDS:
            if out[name] == _DEFAULTS[name]:
                del out[name]
        if "prune_steps" in out:
            out["prune_steps"] = list(self.prune_steps)  # as JSON reads it back
        return out

    @property
    def weights(self) -> dict[str, float]:
        """Weight of each named energy term (keys: :data:`~equigrasp.data.synthesis.energy.TERM_NAMES`)."""
        return {"fc": self.weight_fc, "dis": self.weight_dis, "pen": self.weight_pen,
                "spen": self.weight_spen, "joints": self.weight_joints}

    @property
    def rotation_dim(self) -> int:
        """Number of optimised rotation coordinates (6 for ``rot6d``, 3 for ``axis_angle``)."""
        return 6 if self.rotation == "rot6d" else 3


SHORTCUT_FIELDS = ("first_step", "prune_steps", "prune_keep", "judge_below", "start_rotation_jitter",
                   "start_translation_jitter", "start_joint_jitter")
_DEFAULTS = {f.name: f.default for f in fields(SynthesisConfig)}

# Named configs. "dexgraspnet" is DexGraspNet's own schedule: the dataclass defaults (its weights,
# 6000 steps, 500 grasps per object) with its keypoint E_spen. "fast" is what `equigrasp synth`
# uses: the same weights and annealing curve with the periods halved (temperature and step size
# fall twice as fast per step), stopped after 1500 steps (where DexGraspNet's curve is at step
# 3000), 256 grasps per batch (the cheapest per grasp on one CPU thread: bench/synth_bench.py
# --batch 128 256 512 gives 0.58, 0.36 and 0.45 ms per grasp-step on household/mug); the v1
# datasets were built with it. "quick" is "fast" with E_pen at 1000 object points instead of
# 2000: each step is 1.7x cheaper (E_pen was half of a step), and since E_pen sums over the
# points its pull is halved, so grasps close tighter and more pass the shake test (17 % against
# 13 %); passing grasps go 0.1 mm deeper (1.64 against 1.56 mm). 500 points pass more still but
# exceed the 2 mm mean penetration the datasets allow. Throughput of all, measured in one run:
# BENCHMARKS.md ("Synthesis").
SYNTHESIS_PRESETS: dict[str, SynthesisConfig] = {
    "dexgraspnet": SynthesisConfig(self_penetration="keypoint"),
    "fast": SynthesisConfig(batch_size=256, iterations=1500, annealing_period=15, step_size_period=25,
                            self_penetration="keypoint"),
}
SYNTHESIS_PRESETS["quick"] = replace(SYNTHESIS_PRESETS["fast"], num_object_points=1000)
# "flywheel" is `quick` started at step 500 (T = 3.3, 1000 steps) from a solved dataset's passing
# grasps moved onto the object (`equigrasp synth --flywheel-from DIR`, flywheel.py), judging only
# candidates of final energy <= 3. On shadow-v1's sources, 4 objects x 128 candidates: 34 % pass
# against quick's 18 % (the tail from step 1000 passes 9 %, step 750 20 %; a start's fit needs the
# middle temperatures); E <= 3 judges 68 % of the candidates and loses 3 of 184 passes. Early
# rejection does not pay (keeping the lowest 80 % at any step loses 6-11 % of the passes; the energy
# ranks candidates poorly until the end), so the preset does not prune. BENCHMARKS.md "Synthesis".
SYNTHESIS_PRESETS["flywheel"] = replace(SYNTHESIS_PRESETS["quick"], first_step=500, judge_below=3.0)


def synthesis_preset(name: str) -> SynthesisConfig:
    """The named config of :data:`SYNTHESIS_PRESETS`."""
    from equigrasp.errors import UnknownNameError

    if name not in SYNTHESIS_PRESETS:
        raise UnknownNameError(f"unknown synthesis preset {name!r}; presets: {', '.join(SYNTHESIS_PRESETS)}")
    return SYNTHESIS_PRESETS[name]
