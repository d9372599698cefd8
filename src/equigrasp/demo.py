"""The main job, ``equigrasp demo``: grasps for the default object from the default model, judged.

With no arguments it loads the shipped ``geodexgrasp-shadow`` model and the default object (a
bottle-sized cylinder), samples 64 ShadowHand grasps from a surface cloud of the model's size
(1024 points for the shipped model), ranks them
by their energy against the cloud, judges every one in the MuJoCo shake test, and writes into
``./equigrasp-demo/``:

- ``grasps.h5``: the grasps, best score first (docs/grasp-format.md);
- ``report.md`` / ``report.json``: success, penetration, contacts, diversity, times;
- ``viewer.html``: the grasps in 3-D with their verdicts (one offline file);
- ``best.png``: the best three grasps on the object (passing ones first).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.hands import HandModel
from equigrasp.pretrained import DEFAULT_HAND

DEFAULT_OUT = "equigrasp-demo"
BEST_SHOWN = 3


def posed_link_meshes(hand: HandModel, rotation: torch.Tensor, translation: torch.Tensor,
                      joints: torch.Tensor) -> list[trimesh.Trimesh]:
    """The hand's visual meshes (one per link) posed by FK, object frame; batch of one."""
    T_object_link = hand.forward_kinematics(rotation, translation, joints)[0].double().numpy()
    meshes = []
    for link, mesh in hand.link_meshes().items():
        posed = mesh.copy()
        posed.apply_transform(T_object_link[hand.link_index(link)])
        meshes.append(posed)
    return meshes


def best_indices(success: np.ndarray, count: int = BEST_SHOWN) -> list[int]:
    """The first ``count`` grasps (already best score first), passing ones before failing ones."""
    order = np.argsort(~np.asarray(success, bool), kind="stable")
    return [int(i) for i in order[:count]]


def run_demo(hand_name: str = DEFAULT_HAND, object_id: str | None = None, out_dir: str | os.PathLike = DEFAULT_OUT,
             *, model: str | None = None, num: int = 64, seed: int = 0, preset: str = "default",
             refine: int = 0) -> Iterator[str]:
    """Sample, judge and write the demo's files; yields the lines to print (the use cases are
    :func:`equigrasp.api.sample_grasps` and :func:`equigrasp.api.judge`)."""
    from equigrasp import api
    from equigrasp.hands import get_hand
    from equigrasp.metrics.diversity import diversity
    from equigrasp.pretrained import default_model
    from equigrasp.viz import draw_grasps
    from equigrasp.viz.viewer import write_viewer

    began = time.perf_counter()
    out = Path(out_dir)
    hand = get_hand(hand_name)
    model = model or default_model(hand=hand.name)
    grasps, given, sample_seconds = api.sample_grasps(object_id, model, num, seed=seed, refine_steps=refine, hand=hand.name)
    if given.object is None:
        raise InvalidInputError(f"the demo judges its grasps, which needs a mesh; {object_id} is a {given.kind}: "
                                "use `equigrasp sample --object ...` for clouds and depth images")
    obj = given.object
    if grasps.hand != hand.name:
        raise UnknownNameError(f"model {model!r} makes {grasps.hand} grasps, not {hand.name}; pick a model for {hand.name}")
    extents = " x ".join(f"{1000 * e:.0f}" for e in obj.extents)
    yield f"{len(grasps)} {hand.name} grasps for {obj.name} ({extents} mm) from {model} in {sample_seconds:.2f} s"
    grasps.save(out / "grasps.h5")

    judge_began = time.perf_counter()
    report = api.judge(grasps, obj, preset=preset, method=f"{model} on {obj.name}",
                          settings={"model": model, "seed": seed, "sample_seconds": round(sample_seconds, 3),
                                    "grasps_file": "grasps.h5"})
    judge_seconds = time.perf_counter() - judge_began
    report.objects[0].metrics["sample_time_per_grasp_s"] = sample_seconds / len(grasps)
    report.summary["sample_time_per_grasp_s"] = sample_seconds / len(grasps)
    per_grasp = report.objects[0].per_grasp
    success = np.asarray(per_grasp["success"], bool)
    results = {"success": per_grasp["success"], "penetration_mm": per_grasp["penetration_mm"],
               "score": grasps.scores.tolist()}
    write_viewer(out / "viewer.html", grasps, obj.mesh, results=results,
                 title=f"{len(grasps)} {hand.name} grasps on {obj.name} ({model}, judge: {preset})")
    best = best_indices(success)
    draw_grasps(out / "best.png", obj.mesh,
                [posed_link_meshes(hand, grasps.rotation[i:i + 1], grasps.translation[i:i + 1], grasps.joints[i:i + 1])
                 for i in best],
                [f"grasp {i}: {'passes' if success[i] else 'fails'}, pen. {per_grasp['penetration_mm'][i]:.1f} mm"
                 for i in best],
                title=f"best of {len(grasps)} {hand.name} grasps on {obj.name} ({model})")
    written = report.write(out)

    s = report.summary
    every = diversity(grasps)
    top = success[: max(len(success) // 4, 1)].mean()
    yield f"judge ({preset}) in {judge_seconds:.1f} s:"
    rows = [("success", f"{100 * s['success_rate']:.1f} % ({int(success.sum())} of {len(success)}); "
                        f"top quarter by score {100 * top:.1f} %"),
            ("penetration", f"mean {s['penetration_mean_mm']:.1f} mm, max {s['penetration_max_mm']:.1f} mm"),
            ("contacts", f"{s['contacts_per_grasp']:.1f} per grasp, {s['fingers_in_contact']:.1f} fingers"),
            ("diversity", f"joint std {_figure(every['joint_std_rad'], 3)} rad, rotation "
                          f"{_figure(every['rotation_diversity_deg'], 1)} deg (all grasps)"),
            ("time", f"sampling {sample_seconds:.2f} s, judging {judge_seconds:.1f} s, "
                     f"total {time.perf_counter() - began:.1f} s")]
    for name, value in rows:
        yield f"  {name:12s} {value}"
    files = ["grasps.h5", written["markdown"].name, "viewer.html", "best.png"]
    yield f"wrote {', '.join(str(out / f) for f in files)}"


def _figure(value, digits: int) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"
