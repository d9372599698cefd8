"""Hand registry: names, errors, documented joint layout, limits and directions."""

from __future__ import annotations

import importlib.metadata
import time

import pytest
import torch

from equigrasp.errors import MissingExtraError, UnknownNameError
from equigrasp.hands import HandModel, get_hand, get_spec, hand_names
from extras import needs_hand

DOF = {"shadow": 24, "allegro": 16, "leap": 16, "panda": 2}
SHADOW_JOINTS = ["WRJ1", "WRJ0", "FFJ3", "FFJ2", "FFJ1", "FFJ0", "MFJ3", "MFJ2", "MFJ1", "MFJ0",
                 "RFJ3", "RFJ2", "RFJ1", "RFJ0", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
                 "THJ4", "THJ3", "THJ2", "THJ1", "THJ0"]


def test_registry_lists_every_hand_shadow_first():
    assert hand_names() == ("shadow", "allegro", "leap", "panda")


def test_unknown_hand_error_lists_registered_names():
    with pytest.raises(UnknownNameError) as info:
        get_hand("robotiq")
    message = str(info.value)
    assert "robotiq" in message
    assert all(name in message for name in hand_names())


@pytest.mark.parametrize("name, distribution, extra", [
    ("leap", "envpool-assets-mujoco-large", "leap"),
    ("panda", "envpool-assets-mujoco-large", "panda"),
    ("allegro", "example-robot-data", "allegro"),
])
def test_missing_asset_package_names_the_extra(monkeypatch, name, distribution, extra):
    real = importlib.metadata.distribution

    def fake(dist_name):
        if dist_name == distribution:
            raise importlib.metadata.PackageNotFoundError(dist_name)
        return real(dist_name)

    monkeypatch.setattr(importlib.metadata, "distribution", fake)
    with pytest.raises(MissingExtraError, match=rf"equigrasp\[{extra}\]"):
        HandModel(get_spec(name))  # uncached build


@pytest.mark.parametrize("name", hand_names())
def test_hand_layout(name):
    hand = get_hand(name)
    assert get_hand(name) is hand  # cached
    assert hand.dof == DOF[name] == len(hand.joint_names) == hand.joint_limits.shape[0]
    assert hand.joint_limits.shape == (hand.dof, 2) and hand.joint_limits.dtype == torch.float32
    assert bool((hand.joint_limits[:, 0] < hand.joint_limits[:, 1]).all())
    assert hand.link_names[0] == hand.root_body and hand.link_parents[0] == -1
    assert all(0 <= p < i for i, p in enumerate(hand.link_parents) if i > 0)
    q = hand.canonical_open_pose()
    assert q.shape == (hand.dof,)
    assert bool(((q >= hand.joint_limits[:, 0]) & (q <= hand.joint_limits[:, 1])).all())
    for v in (hand.palm_normal, hand.approach_direction):
        assert v.shape == (3,) and abs(float(v.norm()) - 1.0) < 1e-6
    assert len(hand.fingertip_names) == len(set(hand.fingertip_names)) >= 2
    for a, b in hand.self_collision_pairs:
        i, j = hand.link_names.index(a), hand.link_names.index(b)
        assert hand.link_parents[i] != j and hand.link_parents[j] != i


def test_shadow_joint_names_and_root_follow_the_documented_order():
    hand = get_hand("shadow")
    assert hand.root_body == "robot0:hand mount"
    assert list(hand.joint_names) == [f"robot0:{n}" for n in SHADOW_JOINTS]
    assert hand.fingertip_names == ("index", "middle", "ring", "little", "thumb")
    pairs = set(hand.self_collision_pairs)
    assert ("robot0:ffdistal", "robot0:thdistal") in pairs
    assert ("robot0:palm", "robot0:ffproximal") not in pairs  # adjacent through the knuckle


@needs_hand("panda")
def test_panda_open_pose_is_fully_open():
    hand = get_hand("panda")
    assert hand.canonical_open_pose().tolist() == pytest.approx([0.04, 0.04])


@pytest.mark.usefixtures("one_thread")  # idle torch worker threads would add their spin-wait to the CPU time
def test_shadow_builds_quickly():
    start = time.process_time()  # CPU time of this process: other jobs on the machine do not count
    HandModel(get_spec("shadow"))
    assert time.process_time() - start < 5.0


@pytest.mark.parametrize("name", hand_names())
def test_every_hand_declares_the_object_sizes_it_can_hold(name):
    extent = get_spec(name).graspable_extent
    assert extent is not None and 0 < extent.min_longest < extent.max_longest and extent.max_shortest > 0
    assert extent.why_not([extent.min_longest, extent.min_longest, extent.min_longest]) is None
    assert extent.why_not([0.5 * extent.min_longest] * 3).startswith("longest extent <")
    assert extent.why_not([1.1 * extent.max_longest, 0.01, 0.01]).startswith("longest extent >")
    too_thick = min(1.1 * extent.max_shortest, extent.max_longest)
    assert extent.why_not([extent.max_longest, too_thick, too_thick]).startswith("shortest extent >")


def test_shadow_range_is_what_the_v1_data_supports():
    extent = get_spec("shadow").graspable_extent
    assert extent.why_not([0.04, 0.04, 0.04]) is None  # shadow-v1: 40 mm objects pass 10-17 %
    assert extent.why_not([0.188, 0.121, 0.136]) == "shortest extent > 120 mm (121 mm)"  # piggybank: 0 of 1024
    with pytest.raises(ValueError, match="min_longest"):
        type(extent)(min_longest=0.3, max_longest=0.2, max_shortest=0.1)
