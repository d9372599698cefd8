"""Synthesis shortcuts (issue 16): schedule offset, early rejection, gated judging, the record."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from equigrasp.data.synthesis import SynthesisConfig, synthesise
from equigrasp.data.synthesis.config import SHORTCUT_FIELDS, synthesis_preset
from equigrasp.data.synthesis.optimise import lowest_energy
from equigrasp.data.synthesis.pipeline import dexterous_shard
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.objects import load_object

TINY = SynthesisConfig(batch_size=8, iterations=6, num_object_points=200, self_penetration="keypoint",
                       annealing_period=2, step_size_period=2)


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


@pytest.fixture(scope="module")
def sphere():
    return load_object("primitives/sphere_r040")


def test_a_config_without_shortcuts_records_what_it_recorded_before_them():
    quick = synthesis_preset("quick")
    record = quick.record()
    assert not set(SHORTCUT_FIELDS) & set(record)
    assert record == {k: v for k, v in dataclasses.asdict(quick).items() if k not in SHORTCUT_FIELDS}
    pruned = dataclasses.replace(quick, prune_steps=[300, 600], prune_keep=0.5)
    assert pruned.prune_steps == (300, 600)
    assert pruned.record()["prune_steps"] == [300, 600] and pruned.record()["prune_keep"] == 0.5
    assert SynthesisConfig(**pruned.record()) == pruned  # the record rebuilds the config


@pytest.mark.parametrize("changes, message", [
    ({"prune_steps": (4, 2), "prune_keep": 0.5}, "increasing"),
    ({"prune_steps": (0,), "prune_keep": 0.5}, r"inside \(first_step"),
    ({"prune_steps": (6,), "prune_keep": 0.5}, r"inside \(first_step"),
    ({"prune_steps": (3,)}, "together"),
    ({"prune_keep": 0.5}, "together"),
    ({"prune_steps": (3,), "prune_keep": 0.0}, r"\(0, 1\]"),
    ({"first_step": 6}, r"\[0, iterations=6\)"),
    ({"first_step": -1}, "first_step"),
    ({"judge_below": float("nan")}, "judge_below"),
    ({"start_translation_jitter": -0.1}, "start_translation_jitter"),
])
def test_bad_shortcut_options_fail_fast_and_say_why(changes, message):
    with pytest.raises(InvalidInputError, match=message):
        dataclasses.replace(TINY, **changes)


def test_lowest_energy_keeps_the_lowest_fraction_in_row_order():
    energy = torch.tensor([5.0, 1.0, 3.0, 1.0, 0.5, 9.0, 2.0])
    assert lowest_energy(energy, 0.5).tolist() == [1, 3, 4, 6]  # ceil(3.5) = 4 rows
    assert lowest_energy(energy, 2 / 7).tolist() == [1, 4]  # the tie at 1.0 goes to the earlier row
    assert lowest_energy(energy, 1.0).tolist() == list(range(7))


def test_early_rejection_keeps_the_lowest_energy_candidates(shadow, sphere):
    pruned = dataclasses.replace(TINY, prune_steps=(2, 4), prune_keep=0.5)
    result = synthesise(shadow, sphere, pruned, generator=torch.Generator().manual_seed(3))
    assert result.kept.tolist() == sorted(result.kept.tolist()) and len(result.kept) == 2  # 8 -> 4 -> 2
    assert result.energy.shape == (2,) and result.joints.shape == (2, shadow.dof)
    # the first two steps draw the same numbers with or without pruning: the kept rows are the
    # four of lowest energy after them
    early = synthesise(shadow, sphere, dataclasses.replace(TINY, iterations=2),
                       generator=torch.Generator().manual_seed(3))
    first = lowest_energy(early.energy, 0.5)
    assert set(result.kept.tolist()) <= set(first.tolist())
    again = synthesise(shadow, sphere, pruned, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(again.joints, result.joints, rtol=0, atol=0)
    assert again.kept.tolist() == result.kept.tolist()


def test_first_step_runs_the_tail_of_the_schedule(shadow, sphere):
    tail = synthesise(shadow, sphere, dataclasses.replace(TINY, first_step=4),
                      generator=torch.Generator().manual_seed(0))
    assert tail.history["total"].shape == (3,) and tail.history["accept"].shape == (2,)


def test_gated_judging_stores_only_judged_candidates_and_counts_both(shadow, sphere):
    config = dataclasses.replace(TINY, batch_size=6, iterations=3)
    everything = dexterous_shard("shadow", "primitives/sphere_r040", config, hand=shadow, obj=sphere)
    energy = everything.metrics["energy"]
    threshold = float(np.sort(energy)[2])  # the three lowest pass the gate
    gated = dexterous_shard("shadow", "primitives/sphere_r040", dataclasses.replace(config, judge_below=threshold),
                            hand=shadow, obj=sphere)
    assert gated.attrs["synthesised"] == 6 and gated.candidates == 3 == len(gated.grasp)
    np.testing.assert_array_equal(gated.metrics["energy"], energy[energy <= threshold])
    np.testing.assert_array_equal(gated.success, everything.success[energy <= threshold])
    assert gated.attrs["synthesis"]["judge_below"] == threshold and everything.attrs["synthesised"] == 6
    none = dexterous_shard("shadow", "primitives/sphere_r040", dataclasses.replace(config, judge_below=-1.0),
                           hand=shadow, obj=sphere)
    assert none.candidates == 0 and len(none.grasp) == 0 and none.metrics["shake_passed"].shape == (0, 6)


def test_pruned_rounds_count_synthesised_and_judged(shadow, sphere):
    config = dataclasses.replace(TINY, batch_size=6, iterations=4, prune_steps=(2,), prune_keep=0.5)
    shard = dexterous_shard("shadow", "primitives/sphere_r040", config, hand=shadow, obj=sphere, max_rounds=2)
    assert shard.attrs["synthesised"] == 12 and shard.candidates == 6 == len(shard.grasp)
    assert shard.attrs["method"] == "dexgraspnet-annealing"


def test_devices_are_checked_with_a_clear_error():
    from equigrasp.data.synthesis.optimise import synthesis_device

    assert synthesis_device("cpu") == torch.device("cpu")
    with pytest.raises(InvalidInputError, match="cpu or cuda"):
        synthesis_device("meta")
    with pytest.raises(InvalidInputError, match="not a torch device"):
        synthesis_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(InvalidInputError, match="no CUDA device"):
            synthesis_device("cuda")
