"""Grasp methods. Each satisfies :class:`GraspGenerator`; :class:`OracleGenerator` is the
baseline that returns known grasps (the oracle row of a benchmark)."""

from equigrasp.methods.base import (
    GraspGenerator,
    GraspSampler,
    OracleGenerator,
    check_cloud,
    draw_indices,
)

__all__ = ["GraspGenerator", "GraspSampler", "OracleGenerator", "check_cloud", "draw_indices"]
