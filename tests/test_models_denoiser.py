"""Stage-3 pose denoiser (GeoDexGrasp App. C.2.2 eqs. 33-39) and its light point encoder."""

from __future__ import annotations

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.models.denoiser import DenoiserConfig, PoseDenoiser
from equigrasp.models.point_encoder import PointEncoder, PointEncoderConfig

P, C, N = 7, 6, 64


pytestmark = pytest.mark.usefixtures("one_thread")


def tiny(**kw) -> DenoiserConfig:
    enc = PointEncoderConfig(num_tokens=16, k=8, width=32, layers=1, heads=2,
                             use_normals=kw.pop("use_normals", False), coord_scale=5.0)
    base = dict(pose_dim=P, cond_dim=C, width=32, heads=2, layers=2, time_dim=16, encoder=enc, pose_tokens=2)
    base.update(kw)
    return DenoiserConfig(**base)


def inputs(B=5, dtype=torch.float64, seed=0, normals=False):
    g = torch.Generator().manual_seed(seed)
    pts = 0.1 * torch.randn(B, N, 3, generator=g, dtype=dtype)
    if normals:
        n = torch.randn(B, N, 3, generator=g, dtype=dtype)
        pts = torch.cat([pts, n / n.norm(dim=-1, keepdim=True)], dim=-1)
    return dict(
        h_t=torch.randn(B, P, generator=g, dtype=dtype),
        t=torch.randint(0, 100, (B,), generator=g),
        points=pts,
        shape=torch.randn(B, C, generator=g, dtype=dtype),
        scale=0.05 + 0.1 * torch.rand(B, generator=g, dtype=dtype),
    )


def model(cfg=None, seed=0) -> PoseDenoiser:
    return PoseDenoiser(cfg or tiny(), seed=seed).double().eval()


@pytest.mark.parametrize("normals", [False, True])
def test_shapes_and_finite(normals):
    m = model(tiny(use_normals=normals))
    x = inputs(normals=normals)
    out = m(**x)
    assert out.shape == (5, P) and out.dtype == torch.float64
    assert torch.isfinite(out).all()
    tokens, centres = m.encode_points(x["points"])
    assert tokens.shape == (5, 16, 32) and centres.shape == (5, 16, 3)
    # centres are points of the cloud
    d = torch.cdist(centres, x["points"][..., :3], compute_mode="donot_use_mm_for_euclid_dist").amin(-1)
    assert d.max() < 1e-12


def test_point_order_invariance_exact():
    # FPS without a generator starts at the point farthest from the centroid (not at index 0),
    # kNN groups are sets, max-pooling and attention over the tokens are order-free: for a generic
    # cloud (no distance ties) the output is invariant to the point order up to round-off.
    m, x = model(), inputs()
    g = torch.Generator().manual_seed(3)
    perm = torch.stack([torch.randperm(N, generator=g) for _ in range(5)])
    permuted = torch.gather(x["points"], 1, perm[..., None].expand(-1, -1, 3))
    out, out_p = m(**x), m(**{**x, "points": permuted})
    torch.testing.assert_close(out_p, out, atol=1e-10, rtol=0)
    # a plain index-0 FPS start would not be invariant: the encoder really picks a different
    # centre set when the start changes (so the test above is not vacuous)
    enc = m.encoder
    c0 = enc.centre_indices(x["points"])
    c1 = enc.centre_indices(x["points"], torch.Generator().manual_seed(1))
    assert not torch.equal(c0.sort(-1).values, c1.sort(-1).values)


def test_random_fps_start_follows_generator():
    enc = PointEncoder(PointEncoderConfig(num_tokens=16, k=8, width=32, heads=2)).double()
    pts = inputs()["points"]
    a, _ = enc(pts, generator=torch.Generator().manual_seed(7))
    b, _ = enc(pts, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a, b)


@pytest.mark.parametrize("scale_mode", ["embedding", "product"])
def test_output_depends_on_every_input(scale_mode):
    m, x = model(tiny(scale_mode=scale_mode)), inputs()
    out = m(**x)
    changes = {
        "h_t": x["h_t"] + 0.1,
        "t": (x["t"] + 7) % 100,
        "points": x["points"] + 0.01 * torch.randn(x["points"].shape, generator=torch.Generator().manual_seed(1),
                                                   dtype=torch.float64),
        "shape": x["shape"] + 0.1,
        "scale": x["scale"] * 2.0,
    }
    for name, value in changes.items():
        diff = (m(**{**x, name: value}) - out).abs().amax(-1)
        assert (diff > 1e-4).all(), f"output ignores {name}: {diff}"


def test_tokens_path_equals_points_path_and_broadcasts():
    m, x = model(), inputs(B=1)
    tokens, _ = m.encode_points(x["points"])
    g = torch.Generator().manual_seed(5)
    n = 9
    h = torch.randn(n, P, generator=g, dtype=torch.float64)
    t = torch.randint(0, 100, (n,), generator=g)
    via_points = m(h, t, x["points"], x["shape"], x["scale"])
    via_tokens = m(h, t, shape=x["shape"], scale=x["scale"], tokens=tokens)
    assert torch.equal(via_points, via_tokens)
    # one cloud broadcast to n poses == the cloud repeated n times == one pose at a time
    expanded = m(h, t, shape=x["shape"].expand(n, -1), scale=x["scale"].expand(n),
                 tokens=tokens.expand(n, -1, -1))
    single = torch.cat([m(h[i:i + 1], t[i:i + 1], shape=x["shape"], scale=x["scale"], tokens=tokens)
                        for i in range(n)])
    torch.testing.assert_close(via_tokens, expanded, atol=1e-12, rtol=0)
    torch.testing.assert_close(via_tokens, single, atol=1e-12, rtol=0)


def test_gradients_reach_all_parameters():
    m, x = model(), inputs()
    m.train()
    x["points"].requires_grad_(True)
    m(**x).square().sum().backward()
    for name, p in m.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, f"no gradient reaches {name}"
    assert x["points"].grad.abs().sum() > 0


def test_deterministic_and_seeded_without_global_rng():
    state = torch.get_rng_state()
    a, b, c = model(seed=0), model(seed=0), model(seed=1)
    assert torch.equal(torch.get_rng_state(), state)  # construction leaves the global RNG alone
    x = inputs()
    assert torch.equal(a(**x), b(**x)) and torch.equal(a(**x), a(**x))
    assert not torch.allclose(a(**x), c(**x))


def _clouds(dtype=torch.float32):
    g = torch.Generator().manual_seed(0)
    sphere = torch.randn(N, 3, generator=g, dtype=dtype)
    sphere = 0.05 * sphere / sphere.norm(dim=-1, keepdim=True)
    box = (torch.rand(N, 3, generator=g, dtype=dtype) - 0.5) * torch.tensor([0.2, 0.04, 0.04], dtype=dtype)
    return torch.stack([sphere, box])


def test_training_lowers_denoising_loss():
    # Two objects, each with its own pose cluster; learn eps for h_t = sqrt(ab) h0 + sqrt(1 - ab) eps.
    torch.manual_seed(0)  # nothing below should use it; guards against hidden global draws
    m = PoseDenoiser(tiny(), seed=0)
    clouds = _clouds()
    g = torch.Generator().manual_seed(1)
    centres = torch.stack([torch.full((P,), 1.5), torch.full((P,), -1.5)])
    shapes = torch.randn(2, C, generator=g)
    scales = torch.tensor([0.05, 0.1])
    alpha_bar = torch.cumprod(1 - torch.linspace(1e-3, 0.2, 50), 0)

    def batch(B, gen):
        obj = torch.randint(0, 2, (B,), generator=gen)
        h0 = centres[obj] + 0.05 * torch.randn(B, P, generator=gen)
        t = torch.randint(0, 50, (B,), generator=gen)
        eps = torch.randn(B, P, generator=gen)
        ab = alpha_bar[t][:, None]
        return dict(h_t=ab.sqrt() * h0 + (1 - ab).sqrt() * eps, t=t, shape=shapes[obj], scale=scales[obj]), obj, eps

    def predict(x, obj):  # encode the two clouds once per step, index their tokens per pose
        return m(**x, tokens=m.encode_points(clouds)[0][obj])

    eval_x, eval_obj, eval_eps = batch(128, torch.Generator().manual_seed(2))

    def eval_loss():
        with torch.no_grad():
            return (predict(eval_x, eval_obj) - eval_eps).square().mean().item()

    before = eval_loss()
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    for _ in range(50):
        x, obj, eps = batch(32, g)
        loss = (predict(x, obj) - eps).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = eval_loss()
    assert after < 0.6 * before, (before, after)
    # the conditioning is used: swapping the two objects' clouds, shapes and scales hurts
    swapped = dict(eval_x, shape=shapes[1 - eval_obj], scale=scales[1 - eval_obj])
    with torch.no_grad():
        wrong = (predict(swapped, 1 - eval_obj) - eval_eps).square().mean().item()
    assert wrong > 1.2 * after, (after, wrong)


def test_bad_inputs_raise_clear_errors():
    m, x = model(), inputs()
    cases = [
        (dict(h_t=x["h_t"][:, :-1]), r"h_t must have shape \(B, 7\)"),
        (dict(shape=x["shape"][:3]), r"shape batch 3 must equal the h_t batch 5"),
        (dict(points=x["points"][:2]), r"points batch 2 must equal the h_t batch 5"),
        (dict(t=x["t"][:4]), r"t batch 4"),
        (dict(shape=x["shape"][:, :2]), r"shape must have shape \(B, 6\)"),
        (dict(scale=x["scale"][:, None]), r"scale must have shape \(B,\)"),
        (dict(scale=-x["scale"]), r"scale must be > 0"),
        (dict(points=x["points"].clone().index_fill_(1, torch.tensor([3]), float("nan"))), r"NaN"),
        (dict(points=x["points"][:, :10]), r"at least max\(num_tokens, k\) = 16 points"),
        (dict(points=x["points"][0]), r"\(B, N, 3\)"),
        (dict(h_t=x["h_t"].float()), r"h_t is torch.float32 but the model is torch.float64"),
    ]
    for change, match in cases:
        with pytest.raises(InvalidInputError, match=match):
            m(**{**x, **change})
    tokens, _ = m.encode_points(x["points"])
    with pytest.raises(InvalidInputError, match="exactly one of points"):
        m(**x, tokens=tokens)
    with pytest.raises(InvalidInputError, match=r"tokens must have shape \(B, 16, 32\)"):
        m(x["h_t"], x["t"], shape=x["shape"], scale=x["scale"], tokens=tokens[:, :8])
    with pytest.raises(InvalidInputError, match=r"use_normals=True needs points \(B, N, 6\)"):
        model(tiny(use_normals=True))(**x)


def test_config_validation_and_json_roundtrip():
    with pytest.raises(InvalidInputError, match=r"width \(30\) must be a multiple of heads \(4\)"):
        DenoiserConfig(pose_dim=P, cond_dim=C, width=30, heads=4)
    with pytest.raises(InvalidInputError, match=r"scale_mode must be one of \('embedding', 'product'\)"):
        DenoiserConfig(pose_dim=P, cond_dim=C, scale_mode="hadamard")
    with pytest.raises(InvalidInputError, match="pose_dim must be an integer >= 1"):
        DenoiserConfig(pose_dim=0, cond_dim=C)
    with pytest.raises(InvalidInputError, match="PointEncoderConfig.k must be an integer >= 1"):
        PointEncoderConfig(k=0)
    cfg = tiny(use_normals=True)
    assert DenoiserConfig.from_dict(cfg.to_dict()) == cfg
