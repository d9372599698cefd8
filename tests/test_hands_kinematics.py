"""Forward kinematics against MuJoCo, gradients against finite differences, declared directions."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from equigrasp.geometry.so3 import random_rotation
from equigrasp.hands import get_hand, hand_names
from extras import needs_hand


def random_grasps(hand, batch: int, seed: int, dtype=torch.float64):
    """Uniform rotations, translations within 0.3 m, joints uniform within limits."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = hand.joint_limits[:, 0].to(dtype), hand.joint_limits[:, 1].to(dtype)
    joints = lo + (hi - lo) * torch.rand(batch, hand.dof, generator=g, dtype=dtype)
    rotation = random_rotation(batch, generator=g, dtype=dtype)
    translation = 0.3 * (2 * torch.rand(batch, 3, generator=g, dtype=dtype) - 1)
    return rotation, translation, joints


def _T(rotation, translation) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation.numpy(), translation.numpy()
    return T


@pytest.mark.parametrize("name", hand_names())
def test_fk_matches_mujoco_body_poses(name):
    hand = get_hand(name)
    sim = hand.mujoco_model()
    data = mujoco.MjData(sim.model)
    rotation, translation, joints = random_grasps(hand, 100, seed=1)
    T = hand.forward_kinematics(rotation, translation, joints).numpy()
    pos_err = rot_err = 0.0
    for b in range(100):
        sim.set_state(data, _T(rotation[b], translation[b]), joints[b].numpy())
        mujoco.mj_kinematics(sim.model, data)
        pos_err = max(pos_err, np.abs(data.xpos[sim.link_bodies] - T[b, :, :3, 3]).max())
        rot_err = max(rot_err, np.abs(data.xmat[sim.link_bodies].reshape(-1, 3, 3) - T[b, :, :3, :3]).max())
    assert pos_err < 1e-5 and rot_err < 1e-5


@pytest.mark.parametrize("name", hand_names())
def test_float32_and_float64_agree(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 8, seed=2)
    p64 = hand.surface_points(rotation, translation, joints)
    p32 = hand.surface_points(rotation.float(), translation.float(), joints.float())
    assert p32.dtype == torch.float32 and p64.shape == (8, hand.surface_link_index.numel(), 3)
    assert float((p32.double() - p64).abs().max()) < 1e-5


def test_shadow_fingertips_are_the_model_tip_sites():
    hand = get_hand("shadow")
    sim = hand.mujoco_model()
    data = mujoco.MjData(sim.model)
    rotation, translation, joints = random_grasps(hand, 10, seed=3)
    tips = hand.fingertip_frames(rotation, translation, joints)
    sites = [f"robot0:S_{f}tip" for f in ("ff", "mf", "rf", "lf", "th")]
    for b in range(10):
        sim.set_state(data, _T(rotation[b], translation[b]), joints[b].numpy())
        mujoco.mj_kinematics(sim.model, data)
        expected = np.stack([data.site(s).xpos for s in sites])
        assert np.abs(tips[b, :, :3, 3].numpy() - expected).max() < 1e-6


@needs_hand("allegro")
def test_allegro_fk_matches_pytorch_kinematics_urdf_reading():
    import pytorch_kinematics as pk

    from equigrasp._assets import asset_path
    from equigrasp.hands.allegro import _MODEL

    hand = get_hand("allegro")
    chain = pk.build_chain_from_urdf(asset_path("example-robot-data", _MODEL).read_text())
    chain = chain.to(dtype=torch.float64)
    rotation, translation, joints = random_grasps(hand, 20, seed=4)
    rotation = torch.eye(3, dtype=torch.float64).expand(20, 3, 3)
    translation = torch.zeros(20, 3, dtype=torch.float64)
    ours = hand.forward_kinematics(rotation, translation, joints)
    order = [hand.joint_names.index(n) for n in chain.get_joint_parameter_names()]
    theirs = chain.forward_kinematics(joints[:, order])
    for i, link in enumerate(hand.link_names):
        assert float((theirs[link].get_matrix() - ours[:, i]).abs().max()) < 1e-6, link


def _finite_difference(fn, x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    grad = torch.zeros_like(x)
    flat = grad.view(-1)
    for k in range(x.numel()):
        step = torch.zeros_like(x).view(-1)
        step[k] = eps
        step = step.view_as(x)
        flat[k] = (fn(x + step) - fn(x - step)) / (2 * eps)
    return grad


@pytest.mark.parametrize("name", hand_names())
def test_surface_point_gradients_match_finite_differences(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 2, seed=5)
    weights = torch.randn(2, hand.surface_link_index.numel(), 3, generator=torch.Generator().manual_seed(0),
                          dtype=torch.float64)

    def loss(r, t, q):
        return (hand.surface_points(r, t, q) * weights).sum()

    inputs = [x.clone().requires_grad_(True) for x in (rotation, translation, joints)]
    grads = torch.autograd.grad(loss(*inputs), inputs)
    with torch.no_grad():
        numeric = [
            _finite_difference(lambda r: loss(r, translation, joints), rotation),
            _finite_difference(lambda t: loss(rotation, t, joints), translation),
            _finite_difference(lambda q: loss(rotation, translation, q), joints),
        ]
    for label, g, n in zip(("rotation", "translation", "joints"), grads, numeric):
        assert torch.allclose(g, n, rtol=1e-6, atol=1e-6), label


def _closing_sign(lo: float, hi: float) -> float:
    """+1 / -1 if the range reaches clearly farther on that side of 0, else 0."""
    if hi > 1.25 * abs(lo):
        return 1.0
    if abs(lo) > 1.25 * hi:
        return -1.0
    return 0.0


@pytest.mark.parametrize("name", ["shadow", "allegro", "leap"])
def test_pad_directions_point_where_the_link_closes(name):
    """Closing the nearest joint moves a contact link (its visual centroid) toward its declared pad side."""
    hand = get_hand(name)
    model = hand.mj_model
    eye, zero = torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64)
    q0 = hand.canonical_open_pose().double()[None]
    checked = 0
    for c in hand.spec.contact_links:
        body = model.body(c.link).id
        while model.body_jntnum[body] == 0 and body != 0:
            body = int(model.body_parentid[body])
        if body == 0 or c.link == hand.spec.palm_link:
            continue
        j = hand.joint_names.index(model.joint(int(model.body_jntadr[body])).name)
        sign = _closing_sign(*hand.joint_limits[j].tolist())
        if sign == 0.0:
            continue
        q1 = q0.clone()
        q1[0, j] += 0.1 * sign
        link = hand.link_names.index(c.link)
        before = hand.forward_kinematics(eye, zero, q0)[0, link]
        after = hand.forward_kinematics(eye, zero, q1)[0, link]
        centroid = torch.tensor(hand.surface.points[hand.surface.chunk_link == link].reshape(-1, 3).mean(0))
        moved = (after[:3, :3] - before[:3, :3]) @ centroid + after[:3, 3] - before[:3, 3]
        direction = before[:3, :3].T @ moved
        pad_dir = torch.tensor(c.pad_direction, dtype=torch.float64)
        assert float(direction @ pad_dir) > 0.7 * float(direction.norm()), c.link
        checked += 1
    assert checked >= 6


@pytest.mark.parametrize("name", ["shadow", "allegro", "leap"])
def test_curling_fingers_moves_tips_along_the_palm_normal(name):
    hand = get_hand(name)
    eye, zero = torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64)
    lo, hi = hand.joint_limits[:, 0].double(), hand.joint_limits[:, 1].double()
    q0 = hand.canonical_open_pose().double()[None]
    curled = torch.where(hi > 1.25 * lo.abs(), q0 + 0.3 * (hi - q0), q0)
    moved = (hand.fingertip_frames(eye, zero, curled) - hand.fingertip_frames(eye, zero, q0))[0, :, :3, 3]
    fingers = [i for i, n in enumerate(hand.fingertip_names) if n != "thumb"]
    assert bool((moved[fingers] @ hand.palm_normal.double() > 0.01).all())


@needs_hand("panda")
def test_panda_fingers_lie_along_the_approach_direction():
    hand = get_hand("panda")
    eye, zero = torch.eye(3)[None], torch.zeros(1, 3)
    tips = hand.fingertip_frames(eye, zero, hand.canonical_open_pose()[None])[0, :, :3, 3]
    assert bool((tips @ hand.approach_direction > 0.08).all())
    assert float(tips[0, 1] - tips[1, 1]) == pytest.approx(0.08, abs=1e-6)  # 2 x 0.04 m open


def test_shadow_wrist_and_palm_sit_where_the_importers_expect():
    """REFERENCE.md: at zero wrist angles T_mount_wrist = (0, 0.010, 0.256), T_mount_palm = (0, 0.010, 0.290)."""
    hand = get_hand("shadow")
    eye, zero = torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64)
    T = hand.forward_kinematics(eye, zero, torch.zeros(1, hand.dof, dtype=torch.float64))[0]
    for link, position in (("robot0:wrist", (0, 0.010, 0.256)), ("robot0:palm", (0, 0.010, 0.290))):
        i = hand.link_index(link)
        assert torch.allclose(T[i, :3, 3], torch.tensor(position, dtype=torch.float64), atol=1e-7)
        assert torch.allclose(T[i, :3, :3], torch.eye(3, dtype=torch.float64), atol=1e-7)


@needs_hand("panda")
def test_second_derivatives_need_plain_autograd():
    hand = get_hand("panda")
    rotation, translation, joints = random_grasps(hand, 1, seed=6)
    q = joints.clone().requires_grad_(True)
    tips = hand.pose(rotation, translation, q, analytical_grad=False).fingertip_frames()[..., :3, 3]
    (grad,) = torch.autograd.grad(tips.square().sum(), q, create_graph=True)
    (second,) = torch.autograd.grad(grad.sum(), q)
    # each slide moves its fingertip linearly, so d2/dq2 of |p|^2 is 2 (one unit axis per finger)
    assert torch.allclose(second, torch.full_like(second, 2.0), atol=1e-6)
