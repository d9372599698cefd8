"""Disentangled pre-training: Chamfer distance, SO(3) pose branch, falling and deterministic loss."""

from __future__ import annotations

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import random_rotation
from equigrasp.models.pretrain import (
    DisentangledPretrainer,
    PoseBranch,
    PretrainConfig,
    chamfer_distance,
)
from equigrasp.models.sim3 import SIM3Encoder, Sim3EncoderConfig
from equigrasp.models.vn_encoders import VNEncoderConfig

TOL = 1e-5


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _tiny(backbone: str = "vn_transformer") -> PretrainConfig:
    vn = VNEncoderConfig(latent_dim=8, out_dim=16, knn=8, num_layers=2, num_heads=2)
    return PretrainConfig(encoder=Sim3EncoderConfig(backbone=backbone, vn=vn, min_points=8),
                          num_recon_points=64, pose_hidden=8, shape_hidden=64)


def _box(n: int, half: list[float], g: torch.Generator) -> torch.Tensor:
    """Uniform-ish samples on the surface of a box with half-extents ``half`` (metres)."""
    p = torch.rand(n, 3, generator=g) * 2 - 1
    face = torch.randint(3, (n,), generator=g)
    p[torch.arange(n), face] = torch.randint(2, (n,), generator=g).float() * 2 - 1
    return p * torch.tensor(half)


def _ellipsoid(n: int, radii: list[float], g: torch.Generator) -> torch.Tensor:
    p = torch.randn(n, 3, generator=g)
    return p / p.norm(dim=-1, keepdim=True) * torch.tensor(radii)


@pytest.fixture(scope="module")
def clouds() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return torch.stack([_box(128, [0.05, 0.03, 0.02], g), _ellipsoid(128, [0.04, 0.02, 0.015], g),
                        _box(128, [0.02, 0.02, 0.08], g) + 0.3])


def _brute_chamfer(a: torch.Tensor, b: torch.Tensor, reduction: str) -> torch.Tensor:
    out = []
    for x, y in zip(a, b, strict=True):
        d2 = torch.tensor([[float(((p - q) ** 2).sum()) for q in y] for p in x], dtype=a.dtype)
        agg = torch.sum if reduction == "sum" else torch.mean
        out.append(agg(d2.min(1).values) + agg(d2.min(0).values))
    return torch.stack(out)


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_chamfer_matches_brute_force(reduction):
    g = torch.Generator().manual_seed(0)
    a = torch.randn(2, 9, 3, generator=g, dtype=torch.float64)
    b = torch.randn(2, 13, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(chamfer_distance(a, b, reduction), _brute_chamfer(a, b, reduction), atol=1e-12, rtol=0)
    torch.testing.assert_close(chamfer_distance(a, b, reduction), chamfer_distance(b, a, reduction))
    assert chamfer_distance(a, a[:, torch.randperm(9, generator=g)], reduction).abs().max() < 1e-12


def test_chamfer_gradient_is_finite_at_coincident_points():
    a = torch.randn(1, 6, 3, dtype=torch.float64, requires_grad=True)
    b = torch.cat([a.detach()[:, :3], torch.randn(1, 4, 3, dtype=torch.float64)], 1)
    chamfer_distance(a, b).sum().backward()
    assert torch.isfinite(a.grad).all() and a.grad.abs().max() > 0


def test_chamfer_bad_input():
    with pytest.raises(InvalidInputError, match="batch size"):
        chamfer_distance(torch.rand(2, 5, 3), torch.rand(3, 5, 3))
    with pytest.raises(InvalidInputError, match="reduction"):
        chamfer_distance(torch.rand(2, 5, 3), torch.rand(2, 5, 3), "max")


def _is_so3(R: torch.Tensor) -> None:
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=1e-10, rtol=0)
    torch.testing.assert_close(torch.det(R), torch.ones(R.shape[0], dtype=R.dtype), atol=1e-10, rtol=0)


def test_pose_branch_is_an_equivariant_rotation():
    torch.manual_seed(0)
    pose = PoseBranch(5, 7).double()
    g = torch.Generator().manual_seed(1)
    theta_e = torch.randn(4, 5, 3, generator=g, dtype=torch.float64)
    Q = random_rotation(4, generator=g, dtype=torch.float64)
    R = pose(theta_e)
    _is_so3(R)
    torch.testing.assert_close(pose(theta_e @ Q.transpose(-1, -2)), Q @ R, atol=TOL, rtol=0)


def test_pretrainer_branches_transform_correctly(clouds):
    torch.manual_seed(0)
    model = DisentangledPretrainer(_tiny()).double()
    X = clouds.double()
    g = torch.Generator().manual_seed(2)
    Q = random_rotation(3, generator=g, dtype=torch.float64)
    Xt = 2.5 * X @ Q.transpose(-1, -2) + torch.randn(3, 1, 3, generator=g, dtype=torch.float64)
    out, out_t = model(X), model(Xt)
    _is_so3(out["rotation"])
    torch.testing.assert_close(out_t["rotation"], Q @ out["rotation"], atol=TOL, rtol=0)  # R_r(QX) = Q R_r(X)
    torch.testing.assert_close(out_t["canonical"], out["canonical"], atol=TOL, rtol=0)  # X_r invariant
    rotated = out["reconstruction"] @ Q.transpose(-1, -2)
    torch.testing.assert_close(out_t["reconstruction"], rotated, atol=TOL, rtol=0)  # Y equivariant
    assert out["reconstruction"].shape == (3, 64, 3)
    loss, logs = model.loss(Xt)
    torch.testing.assert_close(loss, model.loss(X)[0], atol=TOL, rtol=0)  # L_pretrain is SIM(3)-invariant
    assert set(logs) == {"chamfer"}


def _losses(out) -> list[float]:
    import csv

    with open(out / "log.csv") as f:
        return [float(row["value"]) for row in csv.DictReader(f) if row["name"] == "loss"]


def _pretrain(clouds, out, backbone="vn_transformer", steps=40, seed=1, batch_size=3):
    from equigrasp.methods.geodexgrasp.train import pretrain_clouds
    from equigrasp.methods.training import TrainConfig

    train = TrainConfig(steps=steps, batch_size=batch_size, lr=3e-3, seed=seed, log_every=1, checkpoint_every=100)
    return pretrain_clouds(clouds, out, _tiny(backbone), train, log=None)


@pytest.mark.parametrize("backbone", ["vn_transformer", "vn_pointnet"])
def test_pretraining_loss_falls_and_is_deterministic(clouds, backbone, tmp_path):
    from equigrasp.methods.geodexgrasp.train import load_encoder

    rng_before = torch.get_rng_state()
    encoder = _pretrain(list(clouds), tmp_path / "a", backbone)
    assert torch.equal(torch.get_rng_state(), rng_before)  # global RNG untouched
    assert isinstance(encoder, SIM3Encoder) and not encoder.training
    losses = _losses(tmp_path / "a")
    assert len(losses) == 40
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < 0.5 * first, (first, last)
    saved = load_encoder(tmp_path / "a")
    for key, value in encoder.state_dict().items():
        torch.testing.assert_close(saved.state_dict()[key], value, atol=0, rtol=0)
    if backbone == "vn_transformer":  # same seed, same run; another seed, another run
        _pretrain(clouds, tmp_path / "b", steps=3)
        assert _losses(tmp_path / "b") == losses[:3]
        _pretrain(clouds, tmp_path / "c", steps=3, seed=2)
        assert _losses(tmp_path / "c") != losses[:3]


def test_pretrain_bad_input(clouds, tmp_path):
    with pytest.raises(InvalidInputError, match="common N"):
        _pretrain([clouds[0], clouds[1, :100]], tmp_path, steps=1)
    degenerate = torch.cat([clouds[:1], torch.full((1, 128, 3), 0.1)])
    with pytest.raises(InvalidInputError, match="degenerate"):
        _pretrain(degenerate, tmp_path, steps=1, batch_size=2)
    with pytest.raises(InvalidInputError, match="fewer than one batch"):
        _pretrain(clouds, tmp_path, steps=1, batch_size=4)
    with pytest.raises(InvalidInputError, match="reduction"):
        PretrainConfig(reduction="max")
