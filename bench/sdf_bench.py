"""Benchmark: signed-distance queries that synthesis and the judge lean on (not a test).

Run: ``python bench/sdf_bench.py`` (2 torch threads, float32, median of several runs).
- object SDF (exact, libigl-backed) for 2,048 and 10,000 points on a built-in object;
- hand SDF (analytic, collision primitives) for B grasps x N object points on ShadowHand.
"""

from __future__ import annotations

import torch
from timing import median_ms

from equigrasp.geometry import random_rotation
from equigrasp.hands import get_hand
from equigrasp.objects import load_object


def object_sdf(object_id: str = "primitives/torus_r040_t010") -> None:
    obj = load_object(object_id)
    g = torch.Generator().manual_seed(0)
    for n in (2048, 10_000):
        points = torch.from_numpy(obj.bounds).float()
        lo, hi = points[0] - 0.02, points[1] + 0.02
        query = lo + (hi - lo) * torch.rand(n, 3, generator=g)

        def forward_backward(q=query):
            q = q.clone().requires_grad_(True)
            obj.signed_distance(q).sum().backward()

        fwd = median_ms(lambda q=query: obj.signed_distance(q))
        print(f"object SDF {obj.name} ({len(obj.mesh.faces)} faces), {n:6d} points: "
              f"forward {fwd:6.1f} ms, forward+backward {median_ms(forward_backward):6.1f} ms")


def hand_sdf(batch: int = 500, points: int = 2000) -> None:
    hand = get_hand("shadow")
    g = torch.Generator().manual_seed(0)
    rotation = random_rotation(batch, generator=g)
    translation = 0.05 * torch.randn(batch, 3, generator=g)
    joints = hand.canonical_open_pose().expand(batch, -1).contiguous()
    cloud = 0.05 * torch.randn(batch, points, 3, generator=g)
    with torch.no_grad():
        fwd = median_ms(lambda: hand.signed_distance(cloud, rotation, translation, joints), runs=3)
    print(f"hand SDF shadow ({len(hand.primitives)} primitives), B={batch} x {points} points: "
          f"forward {fwd:6.1f} ms")


if __name__ == "__main__":
    torch.set_num_threads(2)
    object_sdf()
    hand_sdf()
