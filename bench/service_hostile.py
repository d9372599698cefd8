"""Hostile bodies against the grasp service: what one large body costs the server.

    python bench/service_hostile.py [--case over|limit] [--concurrent 1] [--out FILE]

Starts ``equigrasp serve`` in a subprocess on a free port, waits for /health, then posts
``--concurrent`` bodies at once while one client asks /health back to back. ``--case over``:
``{"points": [[0,0,0], ...], "num": 1}`` with 2,000,000 rows (8 bytes a row: a 16.0 MB body,
just under the 16 MiB limit, ten times the point limit). ``--case limit``: the most points a
request takes (200,000 rows of 6 random numbers, 6 decimals) and then one bad row, so the whole
body (12.9 MB) is parsed and refused (422): the costliest parse within the limits. Then it
announces a 1 MB body, sends 10 bytes of it and waits (up to 60 s) for an answer or a close.

Prints and writes (``--out``, JSON) the status and seconds of each large request, /health latency
(median, max) while they were in, the server's RSS (VmRSS from /proc, sampled every 20 ms)
before, at its peak and 2 s after the last answer, and how long the short body was held.
"""

import argparse
import json
import os
import socket
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
from service_load import served


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def post(url: str, body: bytes, timeout: float) -> tuple[int, str]:
    request = urllib.request.Request(url, data=body, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return response.status, response.read().decode()[:200]
    except urllib.error.HTTPError as error:
        return error.code, error.read().decode()[:200]
    except OSError as error:
        return -1, str(error)


def short_body_held_s(port: int, limit_s: float = 60.0) -> float:
    """Seconds until the server answers (or closes) a POST that announces 1 MB and sends 10 bytes."""
    with socket.create_connection(("127.0.0.1", port), timeout=limit_s) as s:
        s.sendall(b"POST /v1/grasps HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n"
                  b"content-length: 1000000\r\n\r\n{\"num\": 1,")
        began = time.perf_counter()
        try:
            s.recv(4096)
        except TimeoutError:
            pass
        return time.perf_counter() - began


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", choices=("over", "limit"), default="over")
    parser.add_argument("--concurrent", type=int, default=1)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args()

    with served("--timeout", "300") as (server, base):
        if args.case == "over":
            body = json.dumps({"points": [[0, 0, 0]] * 2_000_000, "num": 1}, separators=(",", ":")).encode()
        else:
            cloud = np.round(np.random.default_rng(0).normal(size=(200_000, 6)), 6).tolist()
            body = json.dumps({"points": cloud + [[0, 0, "x"]], "num": 1}).encode()
        time.sleep(1.0)
        rss_before = rss_mb(server.pid)
        samples, health, results = [], [], []
        done = threading.Event()

        def sample_rss():
            while not done.is_set():
                samples.append(rss_mb(server.pid))
                time.sleep(0.02)

        def ask_health():
            while not done.is_set():
                began = time.perf_counter()
                with urllib.request.urlopen(base + "/health", timeout=60) as r:
                    r.read()
                health.append(time.perf_counter() - began)

        def big(index: int):
            began = time.perf_counter()
            status, text = post(base + "/v1/grasps", body, timeout=300)
            results.append({"status": status, "seconds": round(time.perf_counter() - began, 2), "answer": text[:120]})

        watchers = [threading.Thread(target=sample_rss), threading.Thread(target=ask_health)]
        for t in watchers:
            t.start()
        clients = [threading.Thread(target=big, args=(i,)) for i in range(args.concurrent)]
        for t in clients:
            t.start()
        for t in clients:
            t.join()
        time.sleep(2.0)
        done.set()
        for t in watchers:
            t.join()
        rss_after = rss_mb(server.pid)
        held = short_body_held_s(int(base.rsplit(":", 1)[1]))
    lat = np.array(health)
    figures = {"case": args.case, "body_bytes": len(body), "concurrent": args.concurrent, "requests": results,
               "health_s": {"n": len(health), "p50": round(float(np.median(lat)), 3), "max": round(float(lat.max()), 3)},
               "rss_mb": {"before": round(rss_before), "peak": round(max(samples)), "after_2s": round(rss_after)},
               "short_body_held_s": round(held, 2),
               "cpu_count": os.cpu_count(), "load_average_1min_at_end": round(os.getloadavg()[0], 2)}
    print(json.dumps(figures, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(figures, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
