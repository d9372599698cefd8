"""Refinement: a few steps of the synthesis energy on a generator's grasps, against the cloud.

A learned model's grasps are near good ones but often hover a few millimetres off the surface
or sink into it; the judge closes the fingers from where they are, so both fail. Refinement runs
:func:`~equigrasp.data.synthesis.optimise.synthesise` from those grasps (``start=``) on the same
oriented cloud the model saw (:class:`~equigrasp.objects.cloud.CloudObject`: no mesh needed),
with the DexGraspNet energy (force closure, contact distance, penetration, self penetration,
joint limits), as a polish (:data:`REFINE_CONFIG`): small steps that never raise a grasp's
energy, no restart of the annealing, no contact resampling. This is the field's test-time
optimisation (DexGraspNet's and UniDexGrasp's learned baselines use one); the
benchmark reports models with and without it.

Refined grasps are no longer exactly equivariant: RMSProp scales each coordinate by its own
running gradient size. ``bench/geodexgrasp_benchmark.py`` measures what that costs under
rotations.
"""

from __future__ import annotations

import dataclasses

import torch

from equigrasp.data.synthesis.config import SYNTHESIS_PRESETS, SynthesisConfig
from equigrasp.data.synthesis.energy import SynthesisProblem
from equigrasp.data.synthesis.optimise import initial_state, synthesise
from equigrasp.errors import require
from equigrasp.grasp import Grasp
from equigrasp.methods.base import check_cloud
from equigrasp.methods.synthesis import result_grasps
from equigrasp.objects.cloud import CloudObject

# The synthesiser's own "fast" schedule (DexGraspNet's weights and annealing curve at twice its
# pace), stopped after 300 of its 1500 steps: what `--refine` was before issue 17. It restarts the
# annealing at T0 = 18 with 5 mm steps and resamples contacts, which re-synthesises rather than
# polishes: on 64 passing shadow-v1 test grasps (4 objects) only 7.8 % still passed after it.
# bench/geodexgrasp_benchmark.py keeps it for its "synthesiser from its own start" row.
ANNEAL_CONFIG = dataclasses.replace(SYNTHESIS_PRESETS["fast"], iterations=300)
# A polish: the same energy, 0.5 mm / 0.0005 rad RMSProp steps that do not decay, no contact
# resampling, and a Metropolis temperature of 1e-4, so a step that raises a grasp's energy is
# all but never kept (the energy only falls, and stops falling where a step no longer helps).
# The same 64 passing grasps: 98.4 % still pass after 100 steps (/tmp script of issue 17,
# bench/diagnose.py's "dataset+refine" row measures it on any split).
REFINE_CONFIG = dataclasses.replace(SYNTHESIS_PRESETS["fast"], iterations=100, step_size=0.0005,
                                    step_size_period=10**6, starting_temperature=1e-4, switch_probability=0.0)
SCORE_CHUNK = 512


def _cloud_object(grasps: Grasp, cloud: torch.Tensor, hand, generator: torch.Generator | None,
                  caller: str) -> tuple[CloudObject, torch.Generator]:
    """The checked cloud as the synthesiser's object, and the generator (seeded 0 when None)."""
    require(isinstance(grasps, Grasp) and grasps.hand == hand.name,
            f"{caller} needs a Grasp of hand {hand.name!r}, got {getattr(grasps, 'hand', type(grasps).__name__)!r}")
    cloud = check_cloud(cloud, caller)
    require(cloud.shape[1] == 6, f"{caller} needs normals: give an (N, 6) cloud (points + outward unit normals)")
    generator = torch.Generator().manual_seed(0) if generator is None else generator
    return CloudObject(cloud, name=grasps.object_id or "cloud"), generator


def refine(grasps: Grasp, cloud: torch.Tensor, hand, config: SynthesisConfig = REFINE_CONFIG, *,
           generator: torch.Generator | None = None) -> Grasp:
    """``grasps`` (object frame) after ``config.iterations`` synthesis steps against ``cloud``
    ((N, 6) points + outward unit normals, the same frame); joints clipped into the limits."""
    obj, generator = _cloud_object(grasps, cloud, hand, generator, "refine")
    run = dataclasses.replace(config, batch_size=len(grasps),
                              num_object_points=min(config.num_object_points, len(obj.points)))
    return result_grasps(hand, synthesise(hand, obj, run, generator=generator, start=grasps), grasps.object_id)


def energy_scores(grasps: Grasp, cloud: torch.Tensor, hand, config: SynthesisConfig = REFINE_CONFIG, *,
                  generator: torch.Generator | None = None) -> torch.Tensor:
    """(B,) minus the synthesis energy of ``grasps`` against ``cloud`` (higher is better): the
    weighted E_fc + E_dis + E_pen + E_spen + E_joints of ``config``, each grasp's contacts being
    the hand's contact candidates nearest the cloud. On the synthesiser's own candidates the judge
    passes 35 % of those with E < 1, 22 % of 1-2 and 6 % of 2-5 (shadow-v1's shards), so the
    score ranks grasps before any simulation."""
    obj, generator = _cloud_object(grasps, cloud, hand, generator, "energy_scores")
    run = dataclasses.replace(config, num_object_points=min(config.num_object_points, len(obj.points)))
    problem = SynthesisProblem.build(hand, obj, run, generator)
    scores = []
    for start in range(0, len(grasps), SCORE_CHUNK):  # the energy's gradient is taken too: bound the memory
        state = initial_state(problem, generator, start=grasps[start:start + SCORE_CHUNK])
        scores.append(-state.energy.detach().float())
    return torch.cat(scores)


class Refined:
    """A :class:`~equigrasp.methods.base.GraspSampler` whose samples are refined (:func:`refine`): save
    and load the wrapped generator; refinement is a sampling option, not weights.

    Args:
        generator: the wrapped generator (e.g. a trained GeoDexGrasp).
        config: the refinement's synthesis config (default :data:`REFINE_CONFIG`).
        hand: a hand name or HandModel (default: the generator's ``config.hand``).
    """

    def __init__(self, generator, config: SynthesisConfig = REFINE_CONFIG, *, hand=None):
        from equigrasp.hands import get_hand

        require(hasattr(generator, "sample"), f"Refined wraps a grasp generator, got {type(generator).__name__}")
        require(isinstance(config, SynthesisConfig), f"config must be a SynthesisConfig, got {type(config).__name__}")
        if hand is None:
            require(hasattr(getattr(generator, "config", None), "hand"),
                    f"{type(generator).__name__} does not name its hand; pass hand=")
            hand = generator.config.hand
        self.generator, self.config = generator, config
        self.hand = get_hand(hand) if isinstance(hand, str) else hand

    def sample(self, cloud: torch.Tensor, n: int, *, generator: torch.Generator | None = None) -> Grasp:
        """The wrapped generator's ``n`` grasps for ``cloud`` ((N, 6)), refined against it."""
        generator = torch.Generator().manual_seed(0) if generator is None else generator
        grasps = self.generator.sample(cloud, n, generator=generator)
        return refine(grasps, cloud, self.hand, self.config, generator=generator)
