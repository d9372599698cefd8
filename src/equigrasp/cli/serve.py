"""``equigrasp serve``: grasps over HTTP (:mod:`equigrasp.service`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from equigrasp.errors import InvalidInputError
    from equigrasp.service import ServiceLimits, serve

    models = {}
    for entry in args.model:
        name, sep, folder = entry.partition("=")
        if not sep or not name or not folder:
            raise InvalidInputError(f"--model takes NAME=DIR, got {entry!r}")
        models[name] = folder
    limits = ServiceLimits(workers=args.workers, queue=args.queue, timeout_s=args.timeout, max_num=args.max_num)
    serve(args.host, args.port, limits=limits, models=models)
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="serve grasps over HTTP (JSON API, OpenAPI at /openapi.json)")
    p.add_argument("--host", default="127.0.0.1", help="address (127.0.0.1: this machine only; no authentication)")
    p.add_argument("--port", type=int, default=8000, help="port (8000)")
    p.add_argument("--model", action="append", default=[], metavar="NAME=DIR",
                   help="also serve the model saved in DIR as NAME (repeatable)")
    p.add_argument("--workers", type=int, default=1, help="requests computed at once (1)")
    p.add_argument("--queue", type=int, default=16, help="requests that may wait; more are answered 429 (16)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds a request may take, waiting included (120)")
    p.add_argument("--max-num", type=int, default=1024, help="grasps per request (1024)")
    p.set_defaults(run=run)
