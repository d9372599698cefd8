"""The oracle baseline (:class:`~equigrasp.methods.base.OracleGenerator`): grasps drawn from a known
set, saved as ``grasps.h5``; nothing to train."""

from equigrasp.methods.base import OracleGenerator
from equigrasp.methods.registry import MethodSpec

SPEC = MethodSpec(name="oracle", summary="the oracle row: grasps drawn from a known set", model=OracleGenerator)
