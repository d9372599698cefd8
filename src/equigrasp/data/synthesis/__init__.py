"""DexGraspNet-style dexterous grasp synthesis: energy optimisation with simulated annealing.

>>> import torch
>>> from equigrasp.hands import get_hand
>>> from equigrasp.objects import load_object
>>> from equigrasp.data.synthesis import SynthesisConfig, synthesise
>>> result = synthesise(get_hand("shadow"), load_object("primitives/sphere_r040"),
...                     SynthesisConfig(batch_size=8, iterations=300),
...                     generator=torch.Generator().manual_seed(0))  # doctest: +SKIP

Modules: :mod:`.config` (weights, schedule, presets), :mod:`.init` (initial poses),
:mod:`.energy` (the named energy terms), :mod:`.optimise` (RMSProp + annealing),
:mod:`.pipeline` (one object's judged shard), :mod:`.flywheel` (starts from solved objects'
grasps), :mod:`.selection` (which objects and scaled instances a build makes), :mod:`.runner`
(``equigrasp synth``),
:mod:`.antipodal` (Panda: antipodal sampling labelled by a lift-and-shake test).
"""

from equigrasp.data.synthesis.antipodal import (
    AntipodalConfig,
    antipodal_candidates,
    panda_shard,
)
from equigrasp.data.synthesis.config import (
    ROTATION_REPRESENTATIONS,
    SELF_PENETRATION_TERMS,
    SynthesisConfig,
)
from equigrasp.data.synthesis.energy import (
    TERM_NAMES,
    SynthesisProblem,
    energy_terms,
    total_energy,
)
from equigrasp.data.synthesis.init import (
    hull_surface_samples,
    initial_poses,
    palm_frame,
)
from equigrasp.data.synthesis.optimise import (
    SynthesisResult,
    SynthesisState,
    metropolis_accept,
    resample_contacts,
    step_size_at,
    synthesise,
    temperature_at,
)

__all__ = [
    "AntipodalConfig",
    "antipodal_candidates",
    "panda_shard",
    "ROTATION_REPRESENTATIONS",
    "SELF_PENETRATION_TERMS",
    "TERM_NAMES",
    "SynthesisConfig",
    "SynthesisProblem",
    "SynthesisResult",
    "SynthesisState",
    "energy_terms",
    "hull_surface_samples",
    "initial_poses",
    "metropolis_accept",
    "palm_frame",
    "resample_contacts",
    "step_size_at",
    "synthesise",
    "temperature_at",
    "total_energy",
]
