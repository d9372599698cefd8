"""``equigrasp sample``: grasps for an object from a trained model (the shipped default by name).

    equigrasp sample --object primitives/cylinder_r030_h120 --num 64 --out grasps.h5 [--judge]

The object is a built-in id, a mesh, a point cloud or a depth image with its intrinsics
(:mod:`equigrasp.objects.inputs`); the model sees an oriented cloud of ``--points`` points
(default: the model's ``num_points``) and the grasps come back in the input's frame, scored and
best first. ``--rank`` picks the score: ``evaluator`` (the shared grasp evaluator's probability
of passing the judge, :mod:`equigrasp.models.evaluator`), ``energy`` (minus the synthesis energy
against the cloud), ``evaluator+energy`` (both, standardised and summed:
:func:`equigrasp.api.combined_scores`) or ``none`` (the model's order); ``auto``, the default, is
evaluator+energy where an evaluator is shipped for the hand, else the energy. ``--candidates N`` draws N grasps, ranks them and
keeps the best ``--num`` (then ``--refine`` polishes only those). ``--refine K`` polishes the sampled grasps with K
steps of the synthesis energy against that cloud (:mod:`equigrasp.methods.refine`: small steps
that never make a grasp worse).
``--judge`` then runs the shake test (meshes only) and writes its report beside the file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from equigrasp.api import RANKINGS
from equigrasp.errors import InvalidInputError
from equigrasp.pretrained import DEFAULT_METHOD


def run(args: argparse.Namespace) -> int:
    from equigrasp import api

    out = Path(args.out)
    if out.suffix not in (".h5", ".hdf5"):
        raise InvalidInputError(f"--out must be an HDF5 grasp file ending in .h5, got {out}")
    check_writable(out)
    grasps, given, seconds = api.sample_grasps(
        args.object, args.model, args.num, seed=args.seed, points=args.points, refine_steps=args.refine,
        units=args.units, intrinsics=args.intrinsics, mask=args.mask, hand=args.hand, method=args.method,
        rank=args.rank, evaluator=args.evaluator, candidates=args.candidates)
    if args.judge and given.object is None:
        raise InvalidInputError(f"--judge simulates the object, which needs its mesh; {args.object} is a {given.kind} "
                                "(sample without --judge, or give the mesh)")
    try:
        grasps.save(out)
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: cannot write it ({exc.strerror or exc}); pick another --out") from None
    model = args.model or f"{args.method}-{grasps.hand}"
    summary = {"object": given.name, "input": given.kind, "hand": grasps.hand, "model": model, "grasps": len(grasps),
               "seconds": round(seconds, 3), "grasps_per_second": round(len(grasps) / seconds, 1), "file": str(out),
               "notes": list(given.notes)}
    if args.judge:
        report_dir = out.with_name(out.stem + "_report")
        report = api.judge(grasps, given.object, preset=args.preset, method=out.name,
                           settings={"grasps_file": str(out), "model": model})
        report.write(report_dir)
        summary |= {"success_rate": report.summary.get("success_rate"),
                    "penetration_mean_mm": report.summary.get("penetration_mean_mm"), "report": str(report_dir)}
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    for note in given.notes:
        print(note)
    print(f"{summary['grasps']} {summary['hand']} grasps for {summary['object']} from {model} "
          f"in {summary['seconds']:.2f} s ({summary['grasps_per_second']:.0f} grasps/s), best score first -> {out}")
    if args.judge:
        print(f"judge ({args.preset}): success {100 * summary['success_rate']:.1f} %, mean penetration "
              f"{summary['penetration_mean_mm']:.1f} mm; report in {summary['report']}")
    return 0


def check_writable(out: Path) -> None:
    """A clear error, before any sampling, unless a file can be created in ``out``'s folder (made
    if missing) and ``out`` is not a folder: a probe file is created there and removed."""
    import tempfile

    if out.is_dir():
        raise InvalidInputError(f"--out {out} is a folder; give a file name ending in .h5")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out.parent):
            pass
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: its folder {out.parent} cannot be written ({exc.strerror or exc}); "
                                "pick another --out") from None


def add_parser(sub) -> None:
    from equigrasp.methods.registry import method_names
    from equigrasp.objects.inputs import UNITS_HELP, UNITS_NAMES

    generators = ", ".join(method_names("generator"))
    p = sub.add_parser("sample", help="generate grasps for an object with a trained model")
    p.add_argument("--object", default=None,
                   help="object id, mesh (obj stl ply glb), point cloud (ply npy npz pcd) or depth image (png npy "
                        "with --intrinsics); default: the demo's cylinder")
    p.add_argument("--hand", default=None, help="hand (default: the model's; shadow for the shipped model)")
    p.add_argument("--method", default=DEFAULT_METHOD,
                   help=f"method whose shipped model to use, of {generators} ({DEFAULT_METHOD})")
    p.add_argument("--model", default=None, help="model name or saved folder (default: the shipped <method>-<hand>)")
    p.add_argument("--units", default="auto", choices=UNITS_NAMES, help=UNITS_HELP)
    p.add_argument("--intrinsics", default=None, help="camera intrinsics JSON for a depth image (fx fy cx cy)")
    p.add_argument("--mask", default=None, help="object mask for a depth image (non-zero pixels are the object)")
    p.add_argument("--num", type=int, default=64, help="grasps (64)")
    p.add_argument("--candidates", type=int, default=None,
                   help="draw this many, rank them and keep the best --num; --refine then polishes only those "
                        "(default: draw --num)")
    p.add_argument("--out", default="grasps.h5", help="grasp file to write (grasps.h5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cloud and the sampler (0)")
    p.add_argument("--points", type=int, default=None, help="cloud points, from the model's minimum to 1,000,000 (default: the model's)")
    p.add_argument("--refine", type=int, default=0, help="polish steps of the synthesis energy on the grasps against the cloud (0; 100 is plenty)")
    p.add_argument("--rank", default="auto", choices=RANKINGS,
                   help="what orders the grasps: evaluator (probability of passing), energy (synthesis energy on "
                        "the cloud), evaluator+energy (both, standardised and summed), none (the model's order), "
                        "auto (evaluator+energy where an evaluator is shipped for the hand, else energy) (auto)")
    p.add_argument("--evaluator", default=None, help="grasp evaluator folder or shipped name for --rank evaluator "
                                                     "or evaluator+energy (default: the shipped evaluator-<hand>)")
    p.add_argument("--judge", action="store_true", help="run the shake test and write its report")
    p.add_argument("--preset", default="default", help="shake-test preset for --judge: default, dexgraspbench")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(run=run)
