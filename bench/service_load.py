"""Load check of the grasp service: C concurrent clients for D seconds on loopback.

    python bench/service_load.py [--clients 32] [--seconds 60] [--num 16] [--points 1024] [--queue 32]

Starts ``equigrasp serve`` in a subprocess on a free port (one worker, a queue of ``--queue``),
waits for /health, then runs the clients: each posts the same kind of request (an oriented
cloud of a 40 mm sphere, ``--num`` grasps, a new seed every time) back to back. Prints and writes
(``--out``, JSON) the request count, errors by status, latency p50 / p95 / max and throughput.
A 429 counts as an error: with ``--queue`` at least ``clients - 1`` there should be none.
"""

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections import Counter

import numpy as np


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def served(*options: str):
    """An ``equigrasp serve`` on a free loopback port (with ``options``), answering /health;
    yields (the process, its base URL) and stops it on exit."""
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "equigrasp.cli", "serve", "--port", str(port), *options],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while True:
            try:
                with urllib.request.urlopen(base + "/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if server.poll() is not None or time.time() > deadline:
                print(server.stdout.read() if server.stdout else "", file=sys.stderr)
                raise SystemExit("the server did not start")
            time.sleep(0.2)
        yield server, base
    finally:
        server.terminate()
        server.wait(timeout=30)


def sphere(points: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(points, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.round(np.concatenate([0.04 * n, n], axis=1), 6).tolist()


def post(url: str, body: bytes, timeout: float) -> int:
    request = urllib.request.Request(url, data=body, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            response.read()
            return response.status
    except urllib.error.HTTPError as error:
        return error.code
    except OSError:
        return -1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--num", type=int, default=16)
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--queue", type=int, default=32)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args()

    with served("--queue", str(args.queue), "--timeout", "300") as (server, base):
        cloud = sphere(args.points)
        latencies, statuses, lock = [], Counter(), threading.Lock()
        stop_at = time.time() + args.seconds

        def client(index: int):
            seed = index * 100_000
            while time.time() < stop_at:
                seed += 1
                body = json.dumps({"points": cloud, "num": args.num, "seed": seed}).encode()
                began = time.perf_counter()
                status = post(base + "/v1/grasps", body, timeout=300)
                with lock:
                    statuses[status] += 1
                    if status == 200:
                        latencies.append(time.perf_counter() - began)

        began = time.time()
        threads = [threading.Thread(target=client, args=(i,)) for i in range(args.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.time() - began
    ok = statuses.get(200, 0)
    lat = np.array(latencies) if latencies else np.array([float("nan")])
    figures = {"clients": args.clients, "seconds": round(wall, 1), "num": args.num, "points": args.points,
               "queue": args.queue, "requests": sum(statuses.values()), "ok": ok,
               "errors": {str(k): v for k, v in statuses.items() if k != 200},
               "latency_s": {"p50": round(float(np.percentile(lat, 50)), 3), "p95": round(float(np.percentile(lat, 95)), 3),
                             "max": round(float(lat.max()), 3)},
               "requests_per_s": round(ok / wall, 2), "grasps_per_s": round(ok * args.num / wall, 1),
               "cpu_count": os.cpu_count(), "load_average_1min_at_end": round(os.getloadavg()[0], 2)}
    print(json.dumps(figures, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(figures, f, indent=1)
    return 0 if not figures["errors"] else 1


if __name__ == "__main__":
    sys.exit(main())
