"""The errors' helpers: require and require_int (the one integer check of configs)."""

from __future__ import annotations

import pytest

from equigrasp.errors import InvalidInputError, require, require_int


def test_require_int_accepts_ints_in_range_and_returns_them():
    assert require_int(3, "n") == 3
    assert require_int(0, "n", minimum=0) == 0
    assert require_int(8, "n", maximum=8) == 8


@pytest.mark.parametrize("value, kwargs, message", [
    (0, {}, "X.steps must be an integer >= 1, got 0"),
    (1.0, {}, "X.steps must be an integer >= 1, got 1.0"),
    (True, {}, "X.steps must be an integer >= 1, got True"),
    ("2", {}, "X.steps must be an integer >= 1, got '2'"),
    (-1, {"minimum": 0}, "X.steps must be an integer >= 0, got -1"),
    (9, {"maximum": 8}, "X.steps must be an integer in [1, 8], got 9"),
])
def test_require_int_names_the_setting_the_bound_and_the_value(value, kwargs, message):
    with pytest.raises(InvalidInputError) as info:
        require_int(value, "X.steps", **kwargs)
    assert str(info.value) == message


def test_require():
    require(True, "unused")
    with pytest.raises(InvalidInputError, match="what to fix"):
        require(False, "what to fix")


def test_configs_check_their_integers_with_it():
    from equigrasp.data.synthesis import SynthesisConfig
    from equigrasp.data.synthesis.antipodal import AntipodalConfig
    from equigrasp.methods.training import TrainConfig
    from equigrasp.models.vn_denoiser import VNDenoiserConfig
    from equigrasp.sim.config import ShakeConfig

    cases = [
        (lambda: TrainConfig(steps=0), "TrainConfig.steps must be an integer >= 1, got 0"),
        (lambda: SynthesisConfig(batch_size=2.5), "SynthesisConfig.batch_size must be an integer >= 1, got 2.5"),
        (lambda: AntipodalConfig(num_candidates=True), "AntipodalConfig.num_candidates must be an integer >= 1, got True"),
        (lambda: ShakeConfig(noslip_iterations=-1), "ShakeConfig.noslip_iterations must be an integer >= 0, got -1"),
        (lambda: VNDenoiserConfig(pose_dim=7, cond_dim=0), "VNDenoiserConfig.cond_dim must be an integer >= 1, got 0"),
    ]
    for build, message in cases:
        with pytest.raises(InvalidInputError) as info:
            build()
        assert str(info.value) == message
