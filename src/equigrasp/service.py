"""``equigrasp serve``: grasps over HTTP, as JSON, with an OpenAPI document.

    equigrasp serve                       # http://127.0.0.1:8000, the shipped models
    curl -s localhost:8000/health
    curl -s localhost:8000/v1/models
    curl -s -X POST localhost:8000/v1/grasps -H 'content-type: application/json' \\
         -d '{"object": "primitives/sphere_r040", "num": 8}'

``POST /v1/grasps`` takes an object as ``points`` ((N, 3) or (N, 6) with normals), a ``mesh``
(``vertices``, ``faces``) or a built-in ``object`` id, and returns the grasps in that object's
frame, best score first, judged in the shake test on request (meshes and ids only). The schema is
at ``/openapi.json`` (no interactive docs page: it would load scripts from a CDN).

Models load once and stay loaded. A request takes its place in the queue before its body is
read: work (parsing the body included) runs on ``workers`` threads, up to ``queue`` more requests
wait or are still sending their bodies, and one beyond that is answered 429 at once. Bodies over
``max_body_bytes`` get 413 unread, bodies holding more JSON values than any request within the
limits needs 413 unparsed, a body not in within ``read_timeout_s`` 408, clouds, meshes and grasp
counts over their limits 400, and a request not answered within ``timeout_s`` 503. Every error
is ``{"error": message}`` with the message the CLI would print. It binds to 127.0.0.1 unless
told otherwise: there is no authentication.
"""

import asyncio
import ctypes
import dataclasses
import json
import logging
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import torch

from equigrasp import __version__
from equigrasp.errors import (
    EquigraspError,
    MissingExtraError,
    UnknownNameError,
    require,
)


@dataclasses.dataclass(frozen=True)
class ServiceLimits:
    """What one request may ask for, and how much work the service takes on."""

    max_points: int = 200_000
    max_faces: int = 200_000
    max_vertices: int = 200_000
    max_num: int = 1024
    max_judged: int = 64
    max_body_bytes: int = 16 * 1024 * 1024
    timeout_s: float = 120.0
    read_timeout_s: float = 30.0
    workers: int = 1
    queue: int = 16

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name.endswith("_s"):
                require(value > 0, f"ServiceLimits.{field.name} must be > 0 seconds, got {value}")
            else:
                minimum = 0 if field.name == "queue" else 1
                require(value >= minimum, f"ServiceLimits.{field.name} must be >= {minimum}, got {value}")

    @property
    def max_values(self) -> int:
        """The most JSON values (commas plus opening brackets: an upper bound) a body within the
        limits needs: 7 a point (6 numbers and a row), 4 a vertex or face, and some for the other
        fields. Bodies beyond it are refused before they are parsed, which bounds parsing's time
        and memory whatever the body holds."""
        return max(7 * self.max_points, 4 * (self.max_vertices + self.max_faces)) + 256


# a request names at most 14 fields (GraspRequest's and Mesh's); counted as ':', which strings
# may hold too, so with room to spare. Bounds the errors of a body of unknown fields.
MAX_KEYS = 64


class TooManyValues(EquigraspError):
    """A body holds more JSON values than any request within the limits needs (HTTP 413)."""


class Busy(Exception):
    """The queue is full."""


class GraspService:
    """The models, the worker threads and the queue behind the HTTP app.

    Args:
        limits: request and queue limits.
        models: name -> a loaded model or a saved folder, served besides the shipped models
            (requests name models; they never name paths).
        preload: shipped model names loaded at start, so the first request does not wait.
    """

    def __init__(self, limits: ServiceLimits = ServiceLimits(), *, models: dict | None = None,
                 preload: tuple[str, ...] = ()):
        from equigrasp.pretrained import load

        self.limits = limits
        self._extra = {name: load(m) if isinstance(m, str) or hasattr(m, "__fspath__") else m
                       for name, m in (models or {}).items()}
        self._models: dict[str, object] = dict(self._extra)
        self._model_lock = threading.Lock()
        self._executor = ThreadPoolExecutor(limits.workers, thread_name_prefix="equigrasp-worker")
        self._count_lock = threading.Lock()
        self.running = 0
        self.waiting = 0
        for name in preload:
            self.model(name)

    # ------------------------------------------------------------------ models

    def model_names(self) -> list[str]:
        from equigrasp.pretrained import shipped_models

        return sorted(set(shipped_models()) | set(self._extra))

    def model(self, name: str):
        """The model ``name`` (a shipped one or one given at start), loaded on first use."""
        from equigrasp.pretrained import load

        with self._model_lock:
            if name not in self._models:
                if name not in self.model_names():
                    raise UnknownNameError(f"no model {name!r}; served: {', '.join(self.model_names()) or 'none'}")
                self._models[name] = load(name)
            return self._models[name]

    def describe(self) -> list[dict]:
        """One row per served model: name, method, hand, cloud size, whether loaded, parameters."""
        from equigrasp.pretrained import SHIPPED_DIR

        rows = []
        for name in self.model_names():
            loaded = self._models.get(name)
            if loaded is not None:
                config = getattr(loaded, "config", None)
                method = type(loaded).__name__.lower()
                hand, points = getattr(config, "hand", None), getattr(config, "num_points", None)
            else:  # a shipped model not loaded yet: its config file says what it is
                saved = json.loads((SHIPPED_DIR / name / "config.json").read_text())
                method, hand, points = saved.get("method"), saved["config"].get("hand"), saved["config"].get("num_points")
            parameters = None
            if isinstance(loaded, torch.nn.Module):
                parameters = sum(p.numel() for p in loaded.parameters())
            rows.append({"name": name, "method": method, "hand": hand, "num_points": points,
                         "loaded": loaded is not None, "parameters": parameters})
        return rows

    # ------------------------------------------------------------------ queue

    def admit(self) -> None:
        """Take a place in the queue (counted as waiting) for a request whose body is yet to be
        read; :class:`Busy` when ``workers + queue`` requests are already in. The place goes to
        :meth:`submit`, or back with :meth:`leave`."""
        with self._count_lock:
            if self.running + self.waiting >= self.limits.workers + self.limits.queue:
                raise Busy()
            self.waiting += 1

    def leave(self) -> None:
        """Give back a place :meth:`admit` took, for a request that will not be submitted."""
        with self._count_lock:
            self.waiting -= 1

    def submit(self, fn) -> Future:
        """Run ``fn`` on a worker, in the place :meth:`admit` took."""

        def job():
            with self._count_lock:
                self.waiting -= 1
                self.running += 1
            try:
                return fn()
            finally:
                with self._count_lock:
                    self.running -= 1

        def forget_if_cancelled(future: Future) -> None:  # timed out while still waiting: job never ran
            if future.cancelled():
                self.leave()

        future = self._executor.submit(job)
        future.add_done_callback(forget_if_cancelled)
        return future

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ work

    def parse(self, body: bytes) -> dict:
        """The request in ``body`` (JSON bytes), schema-checked; :class:`TooManyValues` before
        parsing a body holding more values than :attr:`ServiceLimits.max_values`, a pydantic
        ``ValidationError`` for one that is not JSON or does not fit the schema. Time and memory
        grow with the values parsed, so both are bounded (docs/service.md)."""
        from equigrasp.service_schema import GraspRequest

        limits = self.limits
        values, keys = body.count(b",") + body.count(b"[") + body.count(b"{"), body.count(b":")
        if values > limits.max_values:
            raise TooManyValues(f"the body holds about {values:,} JSON values; a request takes at most "
                                f"{limits.max_values:,} ({limits.max_points:,} points, or a mesh of "
                                f"{limits.max_vertices:,} vertices and {limits.max_faces:,} faces)")
        if keys > MAX_KEYS:
            raise TooManyValues(f"the body holds {keys:,} object keys (':'); a request names at most {MAX_KEYS}")
        request = GraspRequest.model_validate_json(body)
        fields = dict(request)  # not model_dump(): that would copy every point
        if request.mesh is not None:
            fields["mesh"] = dict(request.mesh)
        return fields

    def answer(self, body: bytes) -> dict:
        """The answer to one ``POST /v1/grasps`` body: :meth:`parse`, then :meth:`grasps`."""
        try:
            return self.grasps(self.parse(body))
        finally:
            if len(body) > 2**20:
                release_free_memory()

    def grasps(self, request: dict) -> dict:
        """The answer to one ``POST /v1/grasps`` body (already schema-checked)."""
        from equigrasp import api
        from equigrasp.methods.registry import get_method
        from equigrasp.pretrained import default_model
        from equigrasp.objects.inputs import builtin_input, cloud_input, mesh_from_arrays, mesh_input

        limits = self.limits
        num, judge = request["num"], request["judge"]
        require(num <= limits.max_num, f"num is at most {limits.max_num} per request, got {num}")
        require(not judge or num <= limits.max_judged,
                f"judged requests take at most {limits.max_judged} grasps (the shake test takes ~0.1 s each), got {num}")
        given_kinds = [k for k in ("points", "mesh", "object") if request.get(k) is not None]
        require(len(given_kinds) == 1, "give exactly one of points, mesh or object, got "
                                       f"{', '.join(given_kinds) or 'none'}")
        hand = request.get("hand")
        name = request.get("model") or default_model(get_method(request["method"]).name, hand)
        model = self.model(name)
        api.check_hand(model, hand, name)
        generator = torch.Generator().manual_seed(request["seed"])
        points = api.model_points(model)
        began = time.perf_counter()
        if request.get("points") is not None:
            rows = request["points"]
            require(len(rows) <= limits.max_points, f"points: at most {limits.max_points:,} per request, got {len(rows):,}")
            width = {len(r) for r in rows}
            require(width <= {3} or width <= {6}, "points must be rows of 3 (x y z) or 6 (x y z nx ny nz) numbers")
            xyz = [r[:3] for r in rows]
            normals = [r[3:] for r in rows] if width == {6} else None
            given = cloud_input(xyz, normals, name="request/points", label="points", points=points,
                                generator=generator, units=request["units"])
        elif request.get("mesh") is not None:
            mesh = request["mesh"]
            require(len(mesh["faces"]) <= limits.max_faces, f"mesh: at most {limits.max_faces:,} faces, got {len(mesh['faces']):,}")
            require(len(mesh["vertices"]) <= limits.max_vertices,
                    f"mesh: at most {limits.max_vertices:,} vertices, got {len(mesh['vertices']):,}")
            given = mesh_input(mesh_from_arrays(mesh["vertices"], mesh["faces"]), name="request/mesh", label="mesh",
                               points=points, generator=generator, units=request["units"])
        else:
            given = builtin_input(request["object"], points=points, generator=generator)
        grasps, sample_seconds = api.sample_for(model, given, num, generator)
        answer = {"model": name, "hand": grasps.hand, "object": given.name, "frame": "the request's object frame (m)",
                  "joint_names": list(grasps.joint_names), "notes": list(given.notes)}
        rows = [{"rotation": grasps.rotation[i].tolist(), "translation": grasps.translation[i].tolist(),
                 "joints": grasps.joints[i].tolist(), "score": float(grasps.scores[i])} for i in range(len(grasps))]
        judged = None
        if judge:
            require(given.object is not None, "judge needs a mesh or an object id; points have no mesh to simulate")
            report = api.judge(grasps, given.object, preset=request["preset"], by=request["judge_name"], method=name)
            per_grasp = report.objects[0].per_grasp
            for row, success, depth in zip(rows, per_grasp["success"], per_grasp["penetration_mm"], strict=True):
                row["success"], row["penetration_mm"] = bool(success), float(depth)
            judged = {"judge": request["judge_name"], "preset": request["preset"], "success_rate": report.summary["success_rate"],
                      "penetration_mean_mm": report.summary["penetration_mean_mm"]}
        answer |= {"grasps": rows, "judge": judged,
                   "seconds": {"sample": round(sample_seconds, 4), "total": round(time.perf_counter() - began, 4)}}
        return answer


def release_free_memory() -> None:
    """Hand freed heap pages back to the OS (glibc's ``malloc_trim``; nothing where there is
    none): a large body's parse frees ~100 MB in its worker's arena, which glibc would keep."""
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (AttributeError, OSError):
        pass


def create_app(service: GraspService):
    """The FastAPI app serving ``service``."""
    try:
        from fastapi import FastAPI, Request
        from fastapi.responses import JSONResponse
        from pydantic import ValidationError
        from starlette.exceptions import HTTPException
        from starlette.requests import ClientDisconnect

        from equigrasp.service_schema import Error, GraspRequest, GraspResponse
    except ImportError as exc:
        raise MissingExtraError("equigrasp serve needs FastAPI and uvicorn: pip install 'equigrasp[serve]'") from exc

    limits = service.limits

    def error(status: int, message: str, headers: dict | None = None) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status, headers=headers)

    errors = {code: {"model": Error} for code in (400, 408, 411, 413, 415, 422, 429, 500, 503)}
    app = FastAPI(title="equigrasp", version=__version__, docs_url=None, redoc_url=None,
                  description="Grasps for robot hands from a point cloud, a mesh or an object id.")

    @app.exception_handler(HTTPException)
    async def http_error(_request, exc: HTTPException):  # 404, 405, ...: the documented shape too
        return error(exc.status_code, str(exc.detail), exc.headers)

    @app.middleware("http")
    async def bounded_body(request: Request, call_next):
        length = request.headers.get("content-length")
        if length is not None and length.isdigit() and int(length) > limits.max_body_bytes:
            return error(413, f"the body is {int(length):,} bytes; the limit is {limits.max_body_bytes:,} "
                              "(send fewer points, or a smaller mesh)")
        if length is None and request.method == "POST":
            return error(411, "send a Content-Length header (chunked bodies are not taken)")
        return await call_next(request)

    @app.get("/health")
    async def health() -> dict:
        return {"status": "ok", "version": __version__, "running": service.running, "waiting": service.waiting,
                "capacity": limits.workers + limits.queue}

    @app.get("/v1/models")
    async def models() -> list[dict]:
        return service.describe()

    # the body is read and parsed here (GraspService.parse, on a worker), not by FastAPI, which
    # would parse all of it on the event loop before any limit: the schema is named by hand
    body_schema = {"$ref": "#/components/schemas/GraspRequest"}

    @app.post("/v1/grasps", response_model=GraspResponse, responses=errors, openapi_extra={
        "requestBody": {"required": True, "content": {"application/json": {"schema": body_schema}}}})
    async def grasps(request: Request):
        media = request.headers.get("content-type", "").partition(";")[0].strip().lower()
        if media != "application/json":
            return error(415, "send the body as JSON, with the header content-type: application/json "
                              f"(got {media or 'no content-type'})")
        try:
            service.admit()
        except Busy:
            return error(429, f"busy: {limits.workers + limits.queue} requests are already in; retry shortly",
                         {"Retry-After": "1"})
        try:
            body = await asyncio.wait_for(request.body(), limits.read_timeout_s)
        except (asyncio.TimeoutError, ClientDisconnect):
            service.leave()
            return error(408, f"the body ({int(request.headers['content-length']):,} bytes announced) did not "
                              f"arrive within {limits.read_timeout_s:g} s")
        except BaseException:
            service.leave()
            raise
        future = service.submit(lambda: service.answer(body))
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), limits.timeout_s)
        except asyncio.TimeoutError:
            return error(503, f"no answer within {limits.timeout_s:g} s; ask for fewer grasps")
        except TooManyValues as exc:
            return error(413, str(exc))
        except ValidationError as exc:
            found = exc.errors(include_url=False, include_input=False)
            parts = [f"{'.'.join(str(p) for p in e['loc']) or 'body'}: {e['msg']}" for e in found[:5]]
            more = f" (and {len(found) - 5:,} more)" if len(found) > 5 else ""
            return error(422, "invalid request: " + "; ".join(parts) + more)
        except EquigraspError as exc:
            return error(400, str(exc))
        except Exception as exc:  # a bug, not bad input: say so, keep serving
            logging.getLogger("equigrasp.service").exception("request failed")
            return error(500, f"internal error ({type(exc).__name__}: {exc}); please report it")

    request_schema = GraspRequest.model_json_schema(ref_template="#/components/schemas/{model}")
    request_schemas = request_schema.pop("$defs", {}) | {"GraspRequest": request_schema}
    fastapi_openapi = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            fastapi_openapi()["components"]["schemas"].update(request_schemas)
        return app.openapi_schema

    app.openapi = openapi
    return app


def serve(host: str = "127.0.0.1", port: int = 8000, *, limits: ServiceLimits = ServiceLimits(),
          models: dict | None = None, preload: tuple[str, ...] = ("geodexgrasp-shadow",)) -> None:
    """Run the service until interrupted (uvicorn, one process)."""
    try:
        import uvicorn
    except ImportError as exc:
        raise MissingExtraError("equigrasp serve needs FastAPI and uvicorn: pip install 'equigrasp[serve]'") from exc
    service = GraspService(limits, models=models, preload=preload)
    app = create_app(service)
    print(f"equigrasp {__version__} serving {', '.join(service.model_names())} on http://{host}:{port} "
          f"(schema: /openapi.json; {limits.workers} worker(s), queue {limits.queue})", flush=True)
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        service.close()
