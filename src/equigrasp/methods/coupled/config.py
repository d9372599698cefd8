"""The coupled baseline's settings: GeoDexGrasp's, with one Euclidean diffusion over the whole pose.

:class:`CoupledConfig` is a :class:`~equigrasp.methods.geodexgrasp.config.GeoDexGraspConfig`
(the same encoder, stage-3 network, schedule, sampler and loss weights; its JSON form is the saved
config) whose diffused vector is ``(6D rotation, t - c, theta)``: 6 + 3 + K numbers. The rotation
stage's fields (``ipdf``, ``weight_rotation``, ``weight_directions``, ``condition_rotation``) are
kept so that one config file can switch between the two methods, and are unused here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from equigrasp.methods.geodexgrasp.config import GeoDexGraspConfig


@dataclass(frozen=True)
class CoupledConfig(GeoDexGraspConfig):
    """Everything that defines a coupled-baseline model (the fields of :class:`GeoDexGraspConfig`).

    Saved configs of GeoDexGrasp models with ``coupled: true`` (before the baseline had its own
    method) read as this config."""

    coupled: ClassVar[bool] = True
    label: ClassVar[str] = "coupled baseline"

    @property
    def pose_dim(self) -> int:
        """Size of the diffused vector: 6 (rotation) + 3 (translation) + K (joints)."""
        return 9 + self.dof
