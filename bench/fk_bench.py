"""Benchmark: ShadowHand FK + surface points for B = 1024 random poses (not a test).

Run: ``python bench/fk_bench.py`` (2 torch threads, float32, median of several runs).
Prints forward-only and forward+backward (of ``points.sum()``) times in milliseconds.
"""

from __future__ import annotations

import torch
from timing import median_ms

from equigrasp.geometry import random_rotation
from equigrasp.hands import get_hand


def _random_inputs(hand, batch: int, generator: torch.Generator):
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    joints = lo + (hi - lo) * torch.rand(batch, hand.dof, generator=generator)
    rotation = random_rotation(batch, generator=generator)
    translation = 0.1 * torch.randn(batch, 3, generator=generator)
    return rotation, translation, joints


def main(batch: int = 1024, runs: int = 15, threads: int = 2) -> None:
    torch.set_num_threads(threads)
    hand = get_hand("shadow")
    rotation, translation, joints = _random_inputs(hand, batch, torch.Generator().manual_seed(0))

    def forward():
        with torch.no_grad():
            hand.surface_points(rotation, translation, joints)

    def forward_backward():
        inputs = [x.clone().requires_grad_(True) for x in (rotation, translation, joints)]
        hand.surface_points(*inputs).sum().backward()

    points = hand.surface.points.shape[0] * hand.surface.points.shape[1]
    print(f"shadow, B={batch}, {points} surface points, {hand.dof} joints, {threads} threads, float32")
    print(f"FK + surface points, forward:          {median_ms(forward, runs):6.1f} ms (median of {runs})")
    print(f"FK + surface points, forward+backward: {median_ms(forward_backward, runs):6.1f} ms (median of {runs})")


if __name__ == "__main__":
    main()
