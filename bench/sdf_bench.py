"""Benchmark: signed-distance queries that synthesis and the judge lean on (not a test).

Run: ``python bench/sdf_bench.py`` (2 torch threads, float32, median of several runs).
- object SDF (exact, libigl-backed) for 2,048 and 10,000 points on a built-in object;
- hand SDF (analytic, collision primitives) for B grasps x N object points on ShadowHand and LEAP
  (71 boxes), exact and with ``max_distance=0``.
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


def hand_sdf(name: str = "shadow", batch: int = 500, points: int = 2000) -> None:
    """Forward and forward+backward (to rotation, translation, joints) of the hand SDF at B object
    clouds, exact (max_distance None) and clamped at 0 (what a penetration term asks for)."""
    hand = get_hand(name)
    g = torch.Generator().manual_seed(0)
    rotation = random_rotation(batch, generator=g)
    translation = 0.05 * torch.randn(batch, 3, generator=g)
    joints = hand.canonical_open_pose().expand(batch, -1).contiguous()
    cloud = 0.05 * torch.randn(batch, points, 3, generator=g)
    for max_distance in (None, 0.0):
        def forward(m=max_distance):
            with torch.no_grad():
                hand.signed_distance(cloud, rotation, translation, joints, max_distance=m)

        def forward_backward(m=max_distance):
            inputs = [x.clone().requires_grad_(True) for x in (rotation, translation, joints)]
            hand.signed_distance(cloud, *inputs, max_distance=m).sum().backward()

        print(f"hand SDF {name} ({len(hand.primitives)} primitives), B={batch} x {points} points, "
              f"max_distance={max_distance}: forward {median_ms(forward, runs=5):7.1f} ms, "
              f"forward+backward {median_ms(forward_backward, runs=5):7.1f} ms")


if __name__ == "__main__":
    torch.set_num_threads(2)
    object_sdf()
    for hand_name in ("shadow", "leap"):
        hand_sdf(hand_name)
