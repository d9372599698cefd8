"""DexGraspNet-style synthesis: named energy terms, annealing rule, determinism, convergence on a sphere."""

from __future__ import annotations

import math

import pytest
import torch

from equigrasp.data.synthesis import (
    TERM_NAMES,
    SynthesisConfig,
    SynthesisProblem,
    energy_terms,
    initial_poses,
    metropolis_accept,
    palm_frame,
    resample_contacts,
    synthesise,
    temperature_at,
    total_energy,
)
from equigrasp.data.synthesis.energy import chosen_contacts
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.objects import load_object
from equigrasp.physics import (
    contact_distance_energy,
    joint_limit_energy,
    penetration_depth_sdf,
)

# a 300-step run with DexGraspNet's decay compressed ~10x (T0 = 18 -> 18 * 0.95^100 = 0.1)
FAST = {"annealing_period": 3, "step_size_period": 5, "num_object_points": 500}


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


@pytest.fixture(scope="module")
def sphere():
    return load_object("primitives/sphere_r040")


def test_config_defaults_are_dexgraspnet_and_errors_list_allowed_values():
    cfg = SynthesisConfig()
    assert cfg.weights == {"fc": 1.0, "dis": 100.0, "pen": 100.0, "spen": 10.0, "joints": 1.0}
    assert (cfg.starting_temperature, cfg.temperature_decay, cfg.annealing_period) == (18.0, 0.95, 30)
    assert (cfg.step_size, cfg.switch_probability, cfg.iterations, cfg.batch_size) == (0.005, 0.5, 6000, 500)
    with pytest.raises(InvalidInputError, match=r"rot6d.*axis_angle"):
        SynthesisConfig(rotation="quaternion")
    with pytest.raises(InvalidInputError, match=r"primitive.*keypoint"):
        SynthesisConfig(self_penetration="mesh")
    with pytest.raises(InvalidInputError, match="weight_pen"):
        SynthesisConfig(weight_pen=-1.0)
    with pytest.raises(InvalidInputError, match="distance_upper"):
        SynthesisConfig(distance_lower=0.1, distance_upper=0.05)


def test_initial_palm_faces_the_surface_from_outside_the_hull(shadow, sphere):
    cfg = SynthesisConfig(batch_size=64)
    R, t, q = initial_poses(shadow, sphere, cfg, torch.Generator().manual_seed(1))
    centre, normal = palm_frame(shadow)
    palm = (R @ centre) + t
    radius = palm.norm(dim=-1)  # sphere of radius 0.04 at the origin: hull point + d n
    assert bool((radius > 0.04 + cfg.distance_lower - 1e-3).all()) and bool((radius < 0.04 + cfg.distance_upper + 1e-3).all())
    facing = ((R @ normal) * (-palm / radius[:, None])).sum(-1)  # cos of angle palm axis vs centre direction
    assert bool((facing >= math.cos(cfg.cone_angle) - 1e-6).all())
    lim = shadow.joint_limits.double()
    assert bool(((q >= lim[:, 0]) & (q <= lim[:, 1])).all())
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-9)


def test_terms_are_named_and_total_is_the_weighted_sum(shadow, sphere):
    cfg = SynthesisConfig(batch_size=4, weight_fc=2.0, weight_dis=30.0, weight_pen=7.0, weight_spen=3.0,
                          weight_joints=5.0, num_object_points=300)
    g = torch.Generator().manual_seed(2)
    problem = SynthesisProblem.build(shadow, sphere, cfg, g)
    R, t, q = (a.float() for a in initial_poses(shadow, sphere, cfg, g))
    q = q + 0.5  # push some joints past their limits
    pose = shadow.pose(R, t, q)
    index = torch.randint(shadow.contact_link_index.shape[0], (4, 4), generator=g)
    terms = energy_terms(problem, pose, q, index)
    assert tuple(terms) == TERM_NAMES
    expected = sum(cfg.weights[n] * terms[n] for n in TERM_NAMES)
    torch.testing.assert_close(total_energy(terms, cfg.weights), expected, rtol=0, atol=0)
    torch.testing.assert_close(terms["dis"], contact_distance_energy(sphere, chosen_contacts(pose, index)))
    torch.testing.assert_close(terms["joints"], joint_limit_energy(q, shadow.joint_limits))
    assert float(terms["joints"].min()) > 0


def test_metropolis_accepts_worse_steps_with_the_boltzmann_probability():
    g = torch.Generator().manual_seed(3)
    n, T = 40000, 2.0
    old = torch.zeros(n, dtype=torch.float64)
    worse = torch.full((n,), T * math.log(2.0), dtype=torch.float64)  # exp(-dE/T) = 0.5
    rate = metropolis_accept(old, worse, T, g).double().mean().item()
    assert abs(rate - 0.5) < 4 * math.sqrt(0.25 / n)
    much_worse = torch.full((n,), T * math.log(10.0), dtype=torch.float64)
    assert abs(metropolis_accept(old, much_worse, T, g).double().mean().item() - 0.1) < 4 * math.sqrt(0.09 / n)
    assert bool(metropolis_accept(old, old - 1.0, T, g).all())  # better: always
    assert temperature_at(0, SynthesisConfig()) == 18.0 and temperature_at(30, SynthesisConfig()) == pytest.approx(17.1)
    with pytest.raises(InvalidInputError):
        metropolis_accept(old, worse, 0.0, g)


def test_contact_resampling_switches_with_probability(shadow):
    g = torch.Generator().manual_seed(4)
    index = torch.zeros(5000, 4, dtype=torch.long)
    new = resample_contacts(index, 1000, 0.5, g)
    assert abs((new != 0).double().mean().item() - 0.5 * 999 / 1000) < 0.02


def test_same_seed_gives_identical_result(shadow, sphere):
    cfg = SynthesisConfig(batch_size=4, iterations=15, **FAST)
    a = synthesise(shadow, sphere, cfg, generator=torch.Generator().manual_seed(5))
    b = synthesise(shadow, sphere, cfg, generator=torch.Generator().manual_seed(5))
    c = synthesise(shadow, sphere, cfg, generator=torch.Generator().manual_seed(6))
    for x, y in ((a.rotation, b.rotation), (a.translation, b.translation), (a.joints, b.joints),
                 (a.contact_index, b.contact_index), (a.energy, b.energy)):
        assert torch.equal(x, y)
    assert not torch.equal(a.translation, c.translation)


def test_annealing_on_a_sphere_converges(shadow, sphere):
    cfg = SynthesisConfig(batch_size=8, iterations=300, **FAST)
    r = synthesise(shadow, sphere, cfg, generator=torch.Generator().manual_seed(0))
    total = r.history["total"]
    assert set(r.history) == set(TERM_NAMES) | {"total", "accept"} and total.shape == (301,)
    pose = shadow.pose(r.rotation, r.translation, r.joints)
    depth_mm = 1000 * penetration_depth_sdf(sphere, pose.surface_points())
    contact_mm = 1000 * sphere.signed_distance(chosen_contacts(pose, r.contact_index)).abs()
    start_contact_mm = 1000 * float(r.history["dis"][0]) / cfg.num_contacts
    print(f"total {total[0]:.2f} -> {total[-1]:.2f}; mean penetration {depth_mm.mean():.2f} mm; "
          f"mean contact distance {start_contact_mm:.1f} -> {contact_mm.mean():.1f} mm")
    assert float(total[-1]) < 0.35 * float(total[0])
    assert float(depth_mm.mean()) < 3.0
    assert float(contact_mm.mean()) < 20.0 and float(contact_mm.mean()) < 0.3 * float(start_contact_mm)
    torch.testing.assert_close(r.energy, total_energy(r.terms, cfg.weights))


@pytest.mark.parametrize("rotation, spen", [("axis_angle", "keypoint"), ("rot6d", "keypoint")])
def test_other_rotation_and_self_penetration_forms_run(shadow, sphere, rotation, spen):
    cfg = SynthesisConfig(batch_size=3, iterations=5, rotation=rotation, self_penetration=spen, **FAST)
    r = synthesise(shadow, sphere, cfg, generator=torch.Generator().manual_seed(7))
    eye = torch.eye(3).expand(3, 3, 3)
    torch.testing.assert_close(r.rotation @ r.rotation.transpose(1, 2), eye, atol=1e-5, rtol=0)
    assert torch.isfinite(r.history["total"]).all() and float(r.history["total"][-1]) < float(r.history["total"][0])


def test_presets_differ_only_where_their_docs_say():
    import dataclasses

    from equigrasp.data.synthesis.config import synthesis_preset
    from equigrasp.errors import UnknownNameError

    fast, quick, dgn = (synthesis_preset(n) for n in ("fast", "quick", "dexgraspnet"))
    assert dataclasses.replace(fast, num_object_points=1000) == quick and fast.num_object_points == 2000
    assert (dgn.iterations, dgn.batch_size, dgn.annealing_period) == (6000, 500, 30)
    with pytest.raises(UnknownNameError, match="quick"):
        synthesis_preset("quik")
