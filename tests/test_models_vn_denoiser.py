"""The once-per-cloud stage-3 denoiser: equivariant tokens, canonical attention equal to the
explicit per-sample computation, invariance of the prediction, training signal."""

from __future__ import annotations

import math

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import random_rotation
from equigrasp.models.vn_denoiser import (
    CanonicalCrossAttention,
    VNDenoiserConfig,
    VNPoseDenoiser,
    gram_features,
)

TINY = dict(pose_dim=7, cond_dim=5, num_tokens=8, k=4, channels=3, width=16, heads=2, layers=2,
            time_dim=8)


pytestmark = pytest.mark.usefixtures("one_thread")


def cloud(b=2, n=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, n, 3, generator=g, dtype=torch.float64) * torch.tensor([0.05, 0.03, 0.02], dtype=torch.float64)
    return x - x.mean(1, keepdim=True)


def test_tokens_are_equivariant():
    model = VNPoseDenoiser(VNDenoiserConfig(**TINY)).double()
    x = cloud()
    Q = random_rotation(1, generator=torch.Generator().manual_seed(1), dtype=torch.float64)[0]
    torch.testing.assert_close(model.encode_points(x @ Q.T), model.encode_points(x) @ Q.T, atol=1e-10, rtol=0)


def test_canonical_attention_equals_attention_to_explicitly_rotated_tokens():
    torch.manual_seed(0)
    attn = CanonicalCrossAttention(width=8, heads=2, vectors=3).double()
    S, L, M = 4, 2, 5
    g = torch.Generator().manual_seed(2)
    x = torch.randn(S, L, 8, generator=g, dtype=torch.float64)
    tokens = torch.randn(1, M, 3, 3, generator=g, dtype=torch.float64)
    gamma = torch.rand(1, 3, generator=g, dtype=torch.float64) + 0.5
    R = random_rotation(S, generator=g, dtype=torch.float64)
    beta = torch.randn(1, 9, generator=g, dtype=torch.float64)
    out = attn(x, tokens, R, gamma, beta)
    # reference: form R^T V per sample (+ beta), project keys/values, ordinary attention
    canon = torch.einsum("sba,mjb->smja", R, tokens[0] * gamma[0, None, :, None]).flatten(2) + beta  # (S, M, 9)
    q = attn.q(x).view(S, L, 2, 4).transpose(1, 2)
    k = attn.k(canon).view(S, M, 2, 4).transpose(1, 2)
    v = attn.v(canon).view(S, M, 2, 4).transpose(1, 2)
    w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(4), dim=-1)
    ref = attn.out((w @ v).transpose(1, 2).reshape(S, L, 8))
    torch.testing.assert_close(out, ref, atol=1e-10, rtol=0)
    # per-sample tokens (Bc = S) give the same as broadcast ones
    torch.testing.assert_close(attn(x, tokens.expand(S, -1, -1, -1), R, gamma.expand(S, -1), beta.expand(S, -1)), out,
                               atol=1e-12, rtol=0)


def test_invariant_keys_equal_attention_to_explicit_canonical_tokens_and_their_gram_features():
    torch.manual_seed(0)
    J = 3
    attn = CanonicalCrossAttention(width=8, heads=2, vectors=J, invariants=J * (J + 1) // 2).double()
    S, L, M = 4, 2, 5
    g = torch.Generator().manual_seed(5)
    x = torch.randn(S, L, 8, generator=g, dtype=torch.float64)
    tokens = torch.randn(1, M, J, 3, generator=g, dtype=torch.float64)
    gamma = torch.ones(1, J, dtype=torch.float64)
    R = random_rotation(S, generator=g, dtype=torch.float64)
    inv = gram_features(tokens)
    torch.testing.assert_close(gram_features(tokens @ R[0]), inv, atol=1e-12, rtol=0)  # invariant
    out = attn(x, tokens, R, gamma, None, inv)
    canon = torch.einsum("sba,mjb->smja", R, tokens[0]).flatten(2)  # (S, M, 3J)
    q = attn.q(x).view(S, L, 2, 4).transpose(1, 2)
    k = (attn.k(canon) + attn.k_inv(inv)).view(S, M, 2, 4).transpose(1, 2)
    v = (attn.v(canon) + attn.v_inv(inv)).view(S, M, 2, 4).transpose(1, 2)
    w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(4), dim=-1)
    ref = attn.out((w @ v).transpose(1, 2).reshape(S, L, 8))
    torch.testing.assert_close(out, ref, atol=1e-10, rtol=0)


@pytest.mark.parametrize("invariant_keys", [False, True])
def test_prediction_depends_only_on_the_canonical_cloud(invariant_keys):
    model = VNPoseDenoiser(VNDenoiserConfig(**TINY, invariant_keys=invariant_keys)).double()
    x, g = cloud(1), torch.Generator().manual_seed(3)
    S = 6
    h = torch.randn(S, 7, generator=g, dtype=torch.float64)
    t = torch.randint(0, 100, (S,), generator=g)
    R = random_rotation(S, generator=g, dtype=torch.float64)
    Q = random_rotation(1, generator=g, dtype=torch.float64)[0]
    shape, scale = torch.randn(1, 5, generator=g, dtype=torch.float64), torch.tensor([0.05], dtype=torch.float64)
    a = model(h, t, model.encode_points(x), R, shape, scale)
    b = model(h, t, model.encode_points(x @ Q.T), Q @ R, shape, scale)  # object and frame both rotated
    torch.testing.assert_close(a, b, atol=1e-9, rtol=0)
    c = model(h, t, model.encode_points(x), R.flip(0), shape, scale)
    assert not torch.allclose(a, c)  # the frame matters


def test_a_few_steps_lower_the_denoising_loss():
    model = VNPoseDenoiser(VNDenoiserConfig(**TINY))
    g = torch.Generator().manual_seed(4)
    x = cloud(2).float()
    R = random_rotation(2, generator=g)
    target = torch.randn(2, 7, generator=g)
    shape, scale = torch.randn(2, 5, generator=g), torch.tensor([0.05, 0.08])
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        loss = (model(torch.zeros(2, 7), torch.tensor([10, 10]), model.encode_points(x), R, shape, scale)
                - target).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0]


def test_bad_shapes_are_clear_errors():
    model = VNPoseDenoiser(VNDenoiserConfig(**TINY))
    with pytest.raises(InvalidInputError, match="h_t"):
        model(torch.zeros(3, 6), torch.zeros(3, dtype=torch.long), torch.zeros(1, 8, 4, 3), torch.eye(3).expand(3, 3, 3),
              torch.zeros(1, 5), torch.ones(1))
    with pytest.raises(InvalidInputError, match="points"):
        model.encode_points(torch.zeros(1, 3, 3))
    with pytest.raises(InvalidInputError):
        VNDenoiserConfig(pose_dim=7, cond_dim=5, width=10, heads=3)


def test_models_saved_with_the_old_fps_module_load():
    """Models saved before FPS came from geometry held an unused PointEncoder's weights (``_fps.``)."""
    model = VNPoseDenoiser(VNDenoiserConfig(**TINY))
    state = model.state_dict()
    assert not any("_fps." in k for k in state)
    old = dict(state) | {"tokens._fps.norm.weight": torch.ones(4), "tokens._fps.centre_mlp.0.bias": torch.zeros(2)}
    fresh = VNPoseDenoiser(VNDenoiserConfig(**TINY))
    fresh.load_state_dict(old)  # strict
    assert all(torch.equal(v, fresh.state_dict()[k]) for k, v in state.items())
