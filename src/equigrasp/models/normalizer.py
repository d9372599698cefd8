"""A per-dimension affine normaliser fitted on the training data and saved with the weights.

Diffusion models denoise in a space where every dimension has unit scale: a wrist translation
in metres (~0.1) and a joint angle in radians (~1) are brought to the same range. The fitted
statistics are buffers, so ``state_dict`` (and ``save_pretrained``) carries them with the
weights (diffusion_policy's ``LinearNormalizer`` does the same).
"""

from __future__ import annotations

import torch

from equigrasp.errors import require, require_int


class Normalizer(torch.nn.Module):
    """``normalize(x) = (x - mean) / std``, ``unnormalize`` its inverse, on the last dimension.

    Args:
        dim: D, the size of the last dimension.
        min_std: floor on the fitted std, so a constant dimension (a joint the data never
            moves) is not blown up.
    """

    def __init__(self, dim: int, min_std: float = 1e-3):
        super().__init__()
        require_int(dim, "Normalizer dim")
        require(min_std > 0, f"min_std must be > 0, got {min_std}")
        self.dim, self.min_std = dim, float(min_std)
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> Normalizer:
        """Set mean and std from ``data`` (M, D), M >= 2, finite."""
        require(data.ndim == 2 and data.shape[1] == self.dim and data.shape[0] >= 2,
                f"fit needs (M >= 2, {self.dim}) data, got {tuple(data.shape)}")
        require(bool(torch.isfinite(data).all()), "fit: data has NaN or infinite values")
        self.mean.copy_(data.mean(0).to(self.mean))
        self.std.copy_(data.std(0).clamp_min(self.min_std).to(self.std))
        self.fitted.fill_(True)
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """(..., D) -> (..., D) unit-scale coordinates."""
        return (x - self.mean.to(x)) / self.std.to(x)

    def unnormalize(self, z: torch.Tensor) -> torch.Tensor:
        """(..., D) unit-scale coordinates -> data units."""
        return z * self.std.to(z) + self.mean.to(z)
