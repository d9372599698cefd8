"""The grasp service, through real HTTP requests to a uvicorn server on 127.0.0.1."""

from __future__ import annotations

import http.client
import json
import socket
import subprocess
import sys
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
from equigrasp.service import GraspService, ServiceLimits, TooManyValues, create_app  # noqa: E402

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

    def send(self, method: str, path: str, body: bytes = b"", headers: dict | None = None):
        """(status, decoded JSON body) of a request with exactly these headers (no content-type unless given)."""
        connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        try:
            connection.request(method, path, body, headers or {})
            response = connection.getresponse()
            return response.status, json.loads(response.read())
        finally:
            connection.close()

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


@pytest.fixture(scope="module")
def small():
    """A server whose limits small bodies reach, with a 0.5 s read timeout."""
    service = GraspService(ServiceLimits(max_points=1000, max_vertices=8, max_faces=1000, read_timeout_s=0.5, queue=2))
    running = Server(service)
    yield running
    running.stop()
    service.close()


EMPTY_ANSWER = {"model": "m", "hand": "shadow", "object": "o", "frame": "f", "joint_names": [], "notes": [],
                "grasps": [], "judge": None, "seconds": {}}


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
    body = schema["paths"]["/v1/grasps"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/GraspRequest"}
    request = schema["components"]["schemas"]["GraspRequest"]
    assert request["additionalProperties"] is False and "Mesh" in schema["components"]["schemas"]
    assert set(request["properties"]) >= {"points", "mesh", "object", "num", "judge"}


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
        ({"mesh": {"vertices": [[0, 0], [1, 0], [0, 1], [1, 1]], "faces": [[0, 1, 2]] * 4}, "num": 2}, 422,
         "mesh.vertices.0: List should have at least 3 items"),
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


def requests_in_background(server, n: int) -> tuple[list[threading.Thread], list[int]]:
    """``n`` grasp requests to ``server``, each from a started thread; their status codes are
    appended to the returned list as they finish."""
    results: list[int] = []
    threads = [threading.Thread(target=lambda: results.append(server.request(
        "/v1/grasps", {"object": "primitives/sphere_r040"})[0])) for _ in range(n)]
    for t in threads:
        t.start()
    return threads, results


def test_a_full_queue_answers_429(server):
    gate = threading.Event()
    service = GraspService(ServiceLimits(queue=1))
    service.grasps = lambda request: gate.wait(30) and EMPTY_ANSWER
    busy = Server(service)
    try:
        threads, results = requests_in_background(busy, 2)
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


def test_unknown_fields_non_booleans_and_bad_json_get_the_error_shape(server):
    sphere = '{"object": "primitives/sphere_r040", "num": 2'
    cases = [
        (sphere + ', "colour": "red"}', "colour: Extra inputs are not permitted"),
        (sphere + ', "judge": "yes"}', "judge: Input should be a valid boolean"),
        (sphere + ', "judge": 1}', "judge: Input should be a valid boolean"),
        ('{"object": "primitives/sphere_r040", "num": "2"}', "num: Input should be a valid integer"),
        ('{"mesh": {"vertices": [], "faces": [], "normals": []}, "num": 2}', "mesh.normals: Extra inputs are not permitted"),
        ('{"points": ' + "[" * 100_000 + "]" * 100_000 + "}", "recursion limit exceeded"),
        (sphere + ', "seed": ' + "1" * 4_300 + "}", "seed: Input should be less than"),
        (sphere + ', "seed": ' + "1" * 4_301 + "}", "number out of range"),  # Python's int() limit
        (sphere, "EOF while parsing"),
        ("[1, 2]", "body: Input should be an object"),
    ]
    for body, message in cases:
        status, answer = server.request("/v1/grasps", raw=body.encode())
        assert (status, set(answer), message in answer["error"]) == (422, {"error"}, True), (body[:80], answer)
    assert server.send("GET", "/nowhere") == (404, {"error": "Not Found"})
    assert server.send("GET", "/v1/grasps") == (405, {"error": "Method Not Allowed"})


def test_a_body_that_is_not_sent_as_json_is_told_to_be(server):
    body = json.dumps({"object": "primitives/sphere_r040", "num": 2}).encode()
    for headers, named in (({}, "no content-type"), ({"content-type": "text/plain"}, "text/plain")):
        status, answer = server.send("POST", "/v1/grasps", body, headers)
        assert status == 415 and "content-type: application/json" in answer["error"] and named in answer["error"]
    assert server.send("POST", "/v1/grasps", body, {"content-type": "application/json; charset=utf-8"})[0] == 200


def test_a_short_body_is_answered_408_after_the_read_timeout(small):
    with socket.create_connection(("127.0.0.1", small.port), timeout=10) as s:
        s.sendall(b"POST /v1/grasps HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\n"
                  b"content-length: 1000\r\n\r\n{\"num\": 1,")
        began = time.perf_counter()
        reply = b""
        while b"}" not in reply:  # the whole (small) answer, or a timeout: the connection was held
            chunk = s.recv(4096)
            assert chunk, f"closed without an answer: {reply!r}"
            reply += chunk
    assert time.perf_counter() - began < 5
    head, _, payload = reply.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 408")
    assert json.loads(payload) == {"error": "the body (1,000 bytes announced) did not arrive within 0.5 s"}
    assert small.request("/health")[1]["waiting"] == 0, "the timed-out request still holds its queue place"


def test_bodies_holding_more_values_than_the_limits_need_are_refused_unparsed(small, monkeypatch):
    from equigrasp import service_schema

    parsed = []
    real = service_schema.GraspRequest

    class Watched:  # GraspService.parse looks the model up when it runs
        @staticmethod
        def model_validate_json(body):
            parsed.append(len(body))
            return real.model_validate_json(body)

    monkeypatch.setattr(service_schema, "GraspRequest", Watched)
    rows = b"[0,0,0]," * 100_000  # 400,000 values, 800 kB: far more than 1,000 points need
    status, answer = small.request("/v1/grasps", raw=b'{"points": [' + rows[:-1] + b"]}")
    assert status == 413 and "400,001 JSON values; a request takes at most 7,256" in answer["error"], answer
    keys = ",".join(f'"k{i}": 0' for i in range(65)).encode()  # unknown fields: one error each, so bounded too
    status, answer = small.request("/v1/grasps", raw=b"{" + keys + b"}")
    assert status == 413 and "65 object keys" in answer["error"], answer
    assert parsed == [], "a body over the value bound was parsed"
    mesh = {"vertices": [[0, 0, 0]] * 9, "faces": [[0, 1, 2]] * 4}  # within the value bound, over max_vertices
    status, answer = small.request("/v1/grasps", {"mesh": mesh, "num": 2})
    assert (status, answer) == (400, {"error": "mesh: at most 8 vertices, got 9"}) and len(parsed) == 1


def test_parsing_takes_a_queue_place_on_a_worker_and_health_stays_answered():
    gate = threading.Event()
    service = GraspService(ServiceLimits(queue=1))
    real_parse = service.parse
    service.parse = lambda body: gate.wait(30) and real_parse(body)
    service.grasps = lambda request: EMPTY_ANSWER
    busy = Server(service)
    try:
        threads, results = requests_in_background(busy, 2)
        deadline = time.time() + 10
        while (service.running, service.waiting) != (1, 1):  # one parsing on the worker, one waiting
            assert time.time() < deadline, "parsing does not take a place in the queue"
            time.sleep(0.02)
        began = time.perf_counter()
        assert busy.request("/health", timeout=5)[1]["running"] == 1
        assert time.perf_counter() - began < 2, "/health waited for the parse"
        status, answer = busy.request("/v1/grasps", {"object": "primitives/sphere_r040"})
        assert status == 429 and "busy" in answer["error"]
        gate.set()
        for t in threads:
            t.join(timeout=30)
        assert results == [200, 200]
    finally:
        gate.set()
        busy.stop()
        service.close()


BOUNDED_PARSE = """
import resource, sys
from concurrent.futures import ThreadPoolExecutor
from equigrasp.service import GraspService, ServiceLimits, TooManyValues

service = GraspService(ServiceLimits())
over = b'{"num": 1, "points": [' + b"[0,0,0]," * 1_999_999 + b'[0,0,0]]}'  # 16 MB, 2 M points
row = b"[0.123456,-0.654321,0.5,0.0,0.6,0.8]"
at_limit = b'{"points": [' + (row + b",") * 199_999 + row + b"]}"  # 7.6 MB, the most points taken
refused = at_limit[:-2] + b',[0,0,"x"]]}'  # parsed whole, then refused
status = lambda key: next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith(key)) * 1024
resource.setrlimit(resource.RLIMIT_AS, (status("VmSize:") + {budget}, resource.RLIM_INFINITY))
try:
    service.parse(over)
    sys.exit("the 2 M point body was parsed")
except TooManyValues as exc:
    print(exc)
print(len(service.parse(at_limit)["points"]))
with ThreadPoolExecutor(1) as worker:  # as the service's
    before = status("VmRSS:")
    print(type(worker.submit(service.answer, refused).exception()).__name__, (status("VmRSS:") - before) // 2**20)
"""


def test_parsing_is_bounded_under_an_address_space_limit():
    # 400 MB over the process's address space at start: parsing the 16 MB body of 2 M points
    # whole took ~850 MB; the largest body within the limits takes ~150 MB (docs/service.md)
    script = BOUNDED_PARSE.replace("{budget}", str(400 * 2**20))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    refused, parsed, answered = done.stdout.splitlines()
    assert "8,000,002 JSON values" in refused and parsed == "200000"
    error, kept_mb = answered.split()  # glibc kept ~70 MB of that parse's freed heap until trimmed
    assert error == "ValidationError" and int(kept_mb) < 32, answered
