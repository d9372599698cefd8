"""The coupled diffusion baseline: rotation, translation and joints in one Euclidean DDPM.

The paper's ablation row a and the DexGraspAnything-style baseline: no IPDF; one diffusion over
``h = (6D rotation, t - c, theta)`` conditioned on the centred, uncanonicalised cloud (object
frame, c = Theta_c), on GeoDexGrasp's encoder, stage-3 networks, losses and samplers. It is a
:class:`~equigrasp.methods.geodexgrasp.model.GeoDexGrasp` that overrides only what is diffused in
which frame; it is not equivariant (it trains with random-rotation augmentation instead).
"""

from __future__ import annotations

import torch

from equigrasp.errors import require
from equigrasp.geometry.so3 import matrix_to_rot6d, rot6d_to_matrix
from equigrasp.grasp import Grasp
from equigrasp.methods.coupled.config import CoupledConfig
from equigrasp.methods.geodexgrasp.model import GeoDexGrasp
from equigrasp.models.sim3 import Sim3Features

METHOD = "coupled"


def is_legacy_coupled(saved: dict) -> bool:
    """A GeoDexGrasp model saved with ``coupled: true`` (the baseline before it had its own method)."""
    config = saved.get("config")
    return saved.get("method") == "geodexgrasp" and isinstance(config, dict) and config.get("coupled") is True


class CoupledDiffusion(GeoDexGrasp):
    """The coupled baseline :class:`~equigrasp.methods.base.GraspGenerator`.

    Args:
        config: a :class:`CoupledConfig` (or its dict); None: the defaults (ShadowHand).
    """

    method = METHOD
    config_class = CoupledConfig
    stages = ("pose", "joint")

    def canonical(self, points: torch.Tensor, normals: torch.Tensor | None, features: Sim3Features,
                  rotation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Points (Bc, N, 3) -> ``x - c`` expanded to the B grasps of ``rotation (B, 3, 3)``."""
        centred = points - features.centroid[:, None, :]
        b = rotation.shape[0]
        return centred.expand(b, -1, -1), None if normals is None else normals.expand(b, -1, -1)

    def stage3_frame(self, rotation: torch.Tensor | None, n: int) -> torch.Tensor:
        """The object frame for every sample (the rotation is diffused, not given)."""
        return torch.eye(3).expand(n, 3, 3)

    def pose_vector(self, grasp_rotation: torch.Tensor, translation: torch.Tensor, joints: torch.Tensor,
                    centroid: torch.Tensor) -> torch.Tensor:
        """(B, P) unnormalised h: (6D rotation, t - c, theta)."""
        return torch.cat([matrix_to_rot6d(grasp_rotation), translation - centroid, joints], dim=-1)

    def split_pose(self, h: torch.Tensor, rotation: torch.Tensor | None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(rotation, centred translation, joints) of an unnormalised h."""
        return rot6d_to_matrix(h[:, :6]), h[:, 6:9], h[:, 9:]

    def object_translation(self, rotation: torch.Tensor, t_hat: torch.Tensor, centroid: torch.Tensor) -> torch.Tensor:
        return centroid + t_hat

    def hand_rotation(self, rotation: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """The diffused rotation itself: the cloud stays in the object frame."""
        return rotation

    def sample_rotations(self, features: Sim3Features, points: torch.Tensor, n: int,
                         generator: torch.Generator) -> None:
        """None: the rotation is part of the diffused pose."""
        return None

    def sample_clouds(self, points: torch.Tensor, normals: torch.Tensor | None, features: Sim3Features,
                      rotation: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One centred cloud for every sample: its tokens broadcast."""
        return points - features.centroid[:, None, :], normals

    @torch.no_grad()
    def sample(self, cloud: torch.Tensor, n: int, *, generator: torch.Generator | None = None,
               sampler: str | None = None, steps: int | None = None,
               rotation: torch.Tensor | None = None, translation: torch.Tensor | None = None) -> Grasp:
        """``n`` grasps for ``cloud`` (:meth:`GeoDexGrasp.sample`; the rotations are sampled, never given)."""
        require(rotation is None and translation is None,
                "the coupled baseline samples its own rotations; leave rotation and translation out")
        return super().sample(cloud, n, generator=generator, sampler=sampler, steps=steps)

    @classmethod
    def saved_by_this(cls, saved: dict) -> bool:
        return saved.get("method") == cls.method or is_legacy_coupled(saved)
