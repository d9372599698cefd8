"""The grasp service, through real HTTP requests to a uvicorn server on 127.0.0.1."""

from __future__ import annotations

import json
import socket
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch

pytest.importorskip("fastapi")
uvicorn = pytest.importorskip("uvicorn")

from equigrasp.hands import get_hand  # noqa: E402
from equigrasp.service import GraspService, ServiceLimits, create_app  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_thread")


class Server:
    """A uvicorn server in a thread, on a free loopback port."""

    def __init__(self, service: GraspService):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        config = uvicorn.Config(create_app(service), host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.time() + 30
        while not self.server.started:
            assert time.time() < deadline, "the server did not start"
            time.sleep(0.05)

    def request(self, path: str, body=None, *, raw: bytes | None = None, timeout: float = 120):
        """(status, decoded JSON body)."""
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        request = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", data=data,
                                         headers={"content-type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=timeout) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as error:
            return error.code, json.loads(error.read())

    def stop(self):
        self.server.should_exit = True
        self.thread.join(timeout=10)


@pytest.fixture(scope="module")
def server():
    service = GraspService(ServiceLimits(max_num=32, max_judged=4, max_body_bytes=2_000_000, queue=4))
    running = Server(service)
    yield running
    running.stop()
    service.close()


def sphere_rows(n=600, radius=0.04, seed=0):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return np.concatenate([radius * normals, normals], axis=1)


def test_health_models_and_schema(server):
    assert server.request("/health") == (200, {"status": "ok", "version": server.request("/health")[1]["version"],
                                                "running": 0, "waiting": 0, "capacity": 5})
    status, models = server.request("/v1/models")
    assert status == 200
    shadow = next(m for m in models if m["name"] == "geodexgrasp-shadow")
    assert shadow["hand"] == "shadow" and shadow["method"] == "geodexgrasp"
    status, schema = server.request("/openapi.json")
    assert status == 200 and "/v1/grasps" in schema["paths"]
    assert "GraspRequest" in schema["components"]["schemas"]


def test_grasps_for_points_come_back_in_the_request_frame_best_first(server):
    rows = sphere_rows()
    rows[:, :3] += [0.5, -0.2, 0.1]  # the object far from the origin: the grasps must follow it
    status, answer = server.request("/v1/grasps", {"points": rows.tolist(), "num": 6, "seed": 1})
    assert status == 200, answer
    assert answer["hand"] == "shadow" and answer["model"] == "geodexgrasp-shadow" and len(answer["grasps"]) == 6
    scores = [g["score"] for g in answer["grasps"]]
    assert scores == sorted(scores, reverse=True)
    hand = get_hand("shadow")
    g = answer["grasps"][0]
    R, t, q = (torch.tensor(g[k], dtype=torch.float64)[None] for k in ("rotation", "translation", "joints"))
    torch.testing.assert_close(R[0] @ R[0].T, torch.eye(3, dtype=torch.float64), atol=1e-5, rtol=0)
    tips = hand.forward_kinematics(R, t, q)[0, :, :3, 3]
    assert float((tips - torch.tensor([0.5, -0.2, 0.1])).norm(dim=1).min()) < 0.15, "the hand is not at the object"
    again = server.request("/v1/grasps", {"points": rows.tolist(), "num": 6, "seed": 1})[1]
    assert again["grasps"] == answer["grasps"], "the same seed must give the same grasps"


def test_object_ids_are_judged_on_request(server):
    status, answer = server.request("/v1/grasps", {"object": "primitives/sphere_r040", "num": 3, "judge": True})
    assert status == 200, answer
    assert all(isinstance(g["success"], bool) and g["penetration_mm"] >= 0 for g in answer["grasps"])
    assert 0.0 <= answer["judge"]["success_rate"] <= 1.0


def test_bad_requests_get_the_cli_messages(server):
    rows = sphere_rows()
    rows[3, 0] = float("nan")
    cases = [
        ({"points": rows.tolist(), "num": 2}, 400, "1 of 600 points with NaN"),
        ({"points": sphere_rows(20).tolist(), "num": 2}, 400, "too sparse"),
        ({"points": (1000 * sphere_rows()[:, :3]).tolist(), "num": 2, "units": "m"}, 400, "looks like millimetres"),
        ({"object": "primitives/sphere_r04", "num": 2}, 400, "did you mean primitives/sphere_r040"),
        ({"object": "primitives/sphere_r040", "num": 33}, 400, "at most 32"),
        ({"object": "primitives/sphere_r040", "num": 5, "judge": True}, 400, "at most 4"),
        ({"points": sphere_rows().tolist(), "num": 2, "judge": True}, 400, "judge needs a mesh"),
        ({"object": "primitives/sphere_r040", "hand": "allegro", "num": 2}, 400, "no shipped geodexgrasp model for hand 'allegro'"),
        ({"object": "primitives/sphere_r040", "model": "/etc", "num": 2}, 400, "no model '/etc'"),
        ({"object": "/etc/hostname", "num": 2}, 400, "not a built-in object id"),
        ({"object": "datasets/x.npy", "num": 2}, 400, "not a built-in object id"),
        ({"mesh": {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                   "faces": [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 99]]}, "num": 2}, 400, "face indices must lie in 0..3"),
        ({"mesh": {"vertices": [[0, 0], [1, 0], [0, 1], [1, 1]], "faces": [[0, 1, 2]] * 4}, "num": 2}, 400,
         "vertices must be (V >= 4, 3)"),
        ({"object": "primitives/sphere_r040", "num": 2, "seed": 2**70}, 422, "seed"),
        ({"num": 2}, 400, "exactly one of points, mesh or object"),
        ({"object": "primitives/sphere_r040", "num": 0}, 422, "num"),
    ]
    for body, code, message in cases:
        status, answer = server.request("/v1/grasps", raw=json.dumps(body).encode())
        assert (status, message in answer.get("error", "")) == (code, True), (body, status, answer)


def test_a_mesh_in_millimetres(server):
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=40.0)  # mm
    body = {"mesh": {"vertices": ball.vertices.tolist(), "faces": ball.faces.tolist()}, "num": 2, "judge": True}
    status, answer = server.request("/v1/grasps", body)
    assert status == 200, answer
    assert answer["object"] == "request/mesh" and any("millimetres" in n for n in answer["notes"])
    assert all(isinstance(g["success"], bool) for g in answer["grasps"])


def test_large_bodies_are_refused_before_parsing(server):
    # announce a body over the limit and send none of it: the answer must come from the header
    # alone (sending the body too races the server closing the connection: a broken pipe)
    import http.client

    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        connection.putrequest("POST", "/v1/grasps")
        connection.putheader("content-type", "application/json")
        connection.putheader("content-length", str(2_000_001))
        connection.endheaders()
        response = connection.getresponse()
        status, answer = response.status, json.loads(response.read())
    finally:
        connection.close()
    assert status == 413 and "limit is 2,000,000" in answer["error"]


def test_a_full_queue_answers_429(server):
    gate = threading.Event()
    service = GraspService(ServiceLimits(queue=1))
    empty = {"model": "m", "hand": "shadow", "object": "o", "frame": "f", "joint_names": [], "notes": [],
             "grasps": [], "judge": None, "seconds": {}}
    service.grasps = lambda request: gate.wait(30) and empty
    busy = Server(service)
    try:
        results = []
        threads = [threading.Thread(target=lambda: results.append(busy.request(
            "/v1/grasps", {"object": "primitives/sphere_r040"})[0])) for _ in range(2)]
        for t in threads:
            t.start()
        deadline = time.time() + 10
        while service.running + service.waiting < 2:
            assert time.time() < deadline
            time.sleep(0.02)
        status, answer = busy.request("/v1/grasps", {"object": "primitives/sphere_r040"})
        assert status == 429 and "busy" in answer["error"]
        assert busy.request("/health")[1]["running"] == 1
    finally:
        gate.set()
        for t in threads:
            t.join(timeout=30)
        busy.stop()
        service.close()


def test_slow_requests_time_out_and_free_their_place():
    gate = threading.Event()
    service = GraspService(ServiceLimits(queue=1, timeout_s=0.5))
    calls = []

    def slow(request):
        calls.append(request)
        gate.wait(30)
        raise RuntimeError("a bug")

    service.grasps = slow
    running = Server(service)
    try:
        results = []
        threads = [threading.Thread(target=lambda: results.append(running.request(
            "/v1/grasps", {"object": "primitives/sphere_r040"}))) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=30)
        assert sorted(status for status, _ in results) == [503, 503]
        assert all("no answer within 0.5 s" in answer["error"] for _, answer in results)
        deadline = time.time() + 10
        while service.waiting:  # the one still queued was cancelled: its place is free again
            assert time.time() < deadline, "a cancelled request still holds its queue place"
            time.sleep(0.02)
        gate.set()
        while service.running:
            assert time.time() < deadline
            time.sleep(0.02)
        assert len(calls) == 1, "the request cancelled in the queue must not run"
        gate.clear()  # now a bug that raises at once: a JSON 500, and the service keeps serving
        status, answer = running.request("/v1/grasps", {"object": "primitives/sphere_r040"})
        assert status == 503  # the gate holds it past the timeout again
        gate.set()
        service.grasps = lambda request: (_ for _ in ()).throw(RuntimeError("a bug"))
        status, answer = running.request("/v1/grasps", {"object": "primitives/sphere_r040"})
        assert (status, answer["error"]) == (500, "internal error (RuntimeError: a bug); please report it")
        assert running.request("/health")[0] == 200
    finally:
        gate.set()
        running.stop()
        service.close()
