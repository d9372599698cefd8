"""The coupled diffusion baseline (DexGraspAnything-style; GeoDexGrasp's ablation row a)."""

import functools

from equigrasp.methods.coupled.config import CoupledConfig
from equigrasp.methods.coupled.model import CoupledDiffusion, is_legacy_coupled
from equigrasp.methods.geodexgrasp import TINY
from equigrasp.methods.geodexgrasp.train import add_arguments, train_command
from equigrasp.methods.registry import MethodSpec

SPEC = MethodSpec(name="coupled", summary="the coupled baseline: rotation, translation and joints in one diffusion",
                  model=CoupledDiffusion, config=CoupledConfig,
                  train=functools.partial(train_command, model_class=CoupledDiffusion),
                  add_arguments=functools.partial(add_arguments, rotation=False), claims=is_legacy_coupled,
                  tiny={k: v for k, v in TINY.items() if k != "ipdf"})

__all__ = ["SPEC", "CoupledConfig", "CoupledDiffusion"]
