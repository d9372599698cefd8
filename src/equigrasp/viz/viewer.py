"""A self-contained HTML page that shows grasps in 3-D: one file, no network, no server.

    write_viewer("viewer.html", grasps, obj.mesh, results={"success": [...], "penetration_mm": [...]})

The page holds the object mesh and the hand's link meshes once (in their own frames) and, per
grasp, the object-frame pose of every link from our forward kinematics, so 64 grasps cost about
as much as one. It draws with three.js, taken from the copy that trimesh ships inside its own
offline viewer template (``trimesh/resources/templates/viewer.zip``), so nothing is fetched.
The page sets ``<body data-status="ready">`` once it has drawn, and ``"error"`` (with the message
in ``#errors``) if anything throws: headless browser tests read that.
"""

from __future__ import annotations

import base64
import functools
import io
import json
import os
import re
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
import trimesh

from equigrasp._io import atomic_write
from equigrasp.errors import InvalidInputError, require
from equigrasp.grasp import Grasp

# where trimesh's template stops being library code (three.js, TrackballControls, GLTFLoader)
# and starts its own page script
_LIBRARY_END = "var camera,controls,scene,renderer,tracklight;"
MAX_GRASPS = 512


@functools.cache
def three_js() -> str:
    """three.js with TrackballControls, from trimesh's bundled offline viewer."""
    template = Path(trimesh.__file__).parent / "resources" / "templates" / "viewer.zip"
    try:
        with zipfile.ZipFile(template) as z:
            text = z.read("viewer.html.template").decode("utf-8")
    except (OSError, KeyError, zipfile.BadZipFile) as e:
        raise RuntimeError(f"trimesh's offline viewer template {template} is missing or unreadable "
                           f"({e}); reinstall trimesh") from e
    start, end = text.find("<script>"), text.find(_LIBRARY_END)
    if start < 0 or end < 0 or "TrackballControls" not in text[start:end]:
        raise RuntimeError(f"trimesh {trimesh.__version__}'s viewer template has a layout equigrasp does "
                           "not know; the viewer was written against trimesh 4.x")
    return text[start + len("<script>"):end]


def _b64(array: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def _mesh_entry(mesh: trimesh.Trimesh, name: str) -> dict:
    return {"name": name, "vertices": _b64(mesh.vertices, "<f4"), "faces": _b64(mesh.faces, "<u4")}


def _object_entry(obj, name: str) -> dict:
    """A mesh, or (N, 3) points (a scanned cloud has no mesh) drawn as dots."""
    if isinstance(obj, trimesh.Trimesh):
        require(len(obj.faces) > 0, "the object mesh has no faces")
        return _mesh_entry(obj, name)
    points = np.asarray(obj, dtype=np.float64)
    require(points.ndim == 2 and points.shape[1] >= 3 and len(points) > 0,
            f"the object must be a trimesh.Trimesh or (N, 3) points, got shape {points.shape}")
    return {"name": name, "points": _b64(points[:, :3], "<f4")}


def viewer_data(grasps: Grasp, object_mesh: trimesh.Trimesh, *, results: Mapping[str, Sequence] | None = None,
                title: str | None = None) -> dict:
    """The page's data: meshes (base64 float32 / uint32), per-grasp link poses, per-grasp results."""
    from equigrasp.eval.report import json_ready
    from equigrasp.hands import get_hand

    require(isinstance(grasps, Grasp), f"the viewer takes a Grasp, got {type(grasps).__name__}")
    require(len(grasps) >= 1, "there are no grasps to show")
    require(len(grasps) <= MAX_GRASPS, f"the viewer shows at most {MAX_GRASPS} grasps, got {len(grasps)}; "
                                       "pass a slice (grasps[:64])")
    hand = get_hand(grasps.hand)
    meshes = hand.link_meshes()
    links = list(meshes)
    index = [hand.link_index(name) for name in links]
    g = grasps.to(torch.float64)
    with torch.no_grad():
        T = hand.forward_kinematics(g.rotation, g.translation, g.joints)[:, index].numpy()  # (B, L, 4, 4)
    info: dict[str, list] = {}
    for key, values in (results or {}).items():
        values = list(values)
        require(len(values) == len(grasps), f"results[{key!r}] has {len(values)} values for {len(grasps)} grasps")
        info[key] = [json_ready(v) for v in values]
    if grasps.scores is not None and "score" not in info:
        info["score"] = [json_ready(v) for v in grasps.scores.tolist()]
    contacts = None if grasps.contacts is None else np.round(grasps.contacts.double().numpy(), 5).tolist()
    return {
        "title": title or f"{len(grasps)} {grasps.hand} grasps on {grasps.object_id or 'the object'}",
        "hand": grasps.hand,
        "object": _object_entry(object_mesh, grasps.object_id or "object"),
        "links": [_mesh_entry(meshes[name], name) for name in links],
        # column-major 4x4 per link (three.js Matrix4.fromArray), metres
        "poses": np.round(T.transpose(0, 1, 3, 2).reshape(len(grasps), len(links), 16), 6).tolist(),
        "contacts": contacts,
        "results": info,
    }


def viewer_html(grasps: Grasp, object_mesh: trimesh.Trimesh, *, results: Mapping[str, Sequence] | None = None,
                title: str | None = None) -> str:
    """The viewer page as one HTML string (see :func:`write_viewer`)."""
    data = json.dumps(viewer_data(grasps, object_mesh, results=results, title=title), allow_nan=False)
    data = data.replace("<", "\\u003c")  # no "</script>" or "<!--" can end the data block early
    parts = {"TITLE": _escape(title or "equigrasp grasps"), "THREE": three_js(), "DATA": data, "APP": _APP}
    return re.sub("@(TITLE|THREE|DATA|APP)@", lambda m: parts[m.group(1)], _PAGE)  # one pass


def write_viewer(path: str | os.PathLike, grasps: Grasp, object_mesh: trimesh.Trimesh, *,
                 results: Mapping[str, Sequence] | None = None, title: str | None = None) -> Path:
    """Write the viewer page for ``grasps`` on ``object_mesh`` (object frame, metres), atomically.

    Args:
        grasps: up to :data:`MAX_GRASPS` grasps of one hand.
        object_mesh: the object, in the grasps' frame: a mesh, or (N, 3) points for a cloud.
        results: optional per-grasp values shown beside each grasp, name -> B values; the names
            ``success`` (bool) and ``penetration_mm`` colour and label the list.
        title: the page's heading.
    """
    html = viewer_html(grasps, object_mesh, results=results, title=title)
    with atomic_write(path, "w") as f:
        f.write(html)
    return Path(path)


def report_results(report_json: str | os.PathLike) -> dict[str, list]:
    """The per-grasp results of a one-object ``report.json`` (``equigrasp eval``) for the viewer."""
    try:
        data = json.loads(Path(report_json).read_text())
        objects = data["objects"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InvalidInputError(f"{report_json} is not an equigrasp report.json ({e})") from e
    require(len(objects) == 1, f"{report_json} reports {len(objects)} objects; the viewer shows one")
    return dict(objects[0]["per_grasp"])


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def screenshot_is_blank(png: bytes | str | os.PathLike, *, tolerance: int = 8) -> bool:
    """Whether a screenshot is one flat colour (the page drew nothing)."""
    from PIL import Image

    source = io.BytesIO(png) if isinstance(png, bytes) else png
    pixels = np.asarray(Image.open(source).convert("RGB"), dtype=np.int16)
    return bool(np.abs(pixels - pixels[0, 0]).max() <= tolerance)


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>@TITLE@</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
 body { margin: 0; font: 13px system-ui, sans-serif; display: flex; height: 100vh; overflow: hidden; }
 #panel { width: 290px; padding: 10px; box-sizing: border-box; overflow-y: auto; border-right: 1px solid #ddd; }
 #view { flex: 1; position: relative; }
 h1 { font-size: 15px; margin: 0 0 6px; }
 #summary { color: #444; margin-bottom: 8px; }
 #nav button { margin-right: 4px; }
 #current { margin: 8px 0; padding: 6px; background: #f4f4f4; white-space: pre-wrap; font-family: monospace; }
 table { border-collapse: collapse; width: 100%; }
 td, th { padding: 2px 4px; text-align: right; }
 tr.grasp { cursor: pointer; } tr.grasp:hover { background: #eef; } tr.selected { background: #dde6ff; }
 .pass { color: #1a7f37; } .fail { color: #b42318; }
 #errors { color: #b42318; white-space: pre-wrap; }
 #help { color: #777; margin-top: 8px; }
</style></head>
<body data-status="loading">
<div id="panel"><h1 id="title"></h1><div id="summary"></div>
<div id="nav"><button id="prev">&larr; prev</button><button id="next">next &rarr;</button>
<label><input type="checkbox" id="all"> all passing</label></div>
<div id="current"></div><table id="list"></table>
<div id="help">drag: rotate, right-drag: pan, wheel: zoom, arrow keys: previous / next grasp</div>
<div id="errors"></div></div>
<div id="view"></div>
<script>
 // every error and console.error, from three.js too, marks the page failed and is shown
 window.equigraspFail = function (message) {
   document.body.dataset.status = "error";
   document.getElementById("errors").textContent += message + "\\n";
 };
 window.addEventListener("error", function (e) { window.equigraspFail(String(e.message || e)); });
 (function () {
   const original = console.error.bind(console);
   console.error = function () { window.equigraspFail(Array.from(arguments).join(" ")); original.apply(null, arguments); };
 })();
</script>
<script>@THREE@</script>
<script id="grasp-data" type="application/json">@DATA@</script>
<script>@APP@</script>
</body></html>
"""

_APP = r"""
(function () {
  "use strict";
  const fail = window.equigraspFail;
  try {
    const data = JSON.parse(document.getElementById("grasp-data").textContent);
    const results = data.results || {};
    const count = data.poses.length;
    const success = results.success || null;
    const pen = results.penetration_mm || null;
    function bytes(b64) {
      const s = atob(b64), out = new Uint8Array(s.length);
      for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
      return out.buffer;
    }
    function geometry(entry) {
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(bytes(entry.vertices)), 3));
      g.setIndex(new THREE.BufferAttribute(new Uint32Array(bytes(entry.faces)), 1));
      g.computeVertexNormals();
      return g;
    }
    const view = document.getElementById("view");
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0xffffff);
    const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio);
    view.appendChild(renderer.domElement);
    const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 10);
    scene.add(new THREE.AmbientLight(0xffffff, 0.45));
    const light = new THREE.DirectionalLight(0xffffff, 0.8);
    scene.add(light);

    let objectMesh;
    if (data.object.points) {  // a scanned cloud: dots
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(bytes(data.object.points)), 3));
      objectMesh = new THREE.Points(g, new THREE.PointsMaterial({ color: 0xd98c40, size: 0.003 }));
    } else {
      objectMesh = new THREE.Mesh(geometry(data.object),
        new THREE.MeshPhongMaterial({ color: 0xd98c40, side: THREE.DoubleSide }));
    }
    scene.add(objectMesh);
    const linkGeometries = data.links.map(geometry);
    const colours = { pass: 0x5aa469, fail: 0xc0645a, none: 0x8ca6cc };
    function handGroup(i, opacity) {
      const kind = success ? (success[i] ? "pass" : "fail") : "none";
      const material = new THREE.MeshPhongMaterial({ color: colours[kind], transparent: opacity < 1,
                                                     opacity: opacity, side: THREE.DoubleSide });
      const group = new THREE.Group();
      linkGeometries.forEach(function (g, l) {
        const m = new THREE.Mesh(g, material);
        m.matrixAutoUpdate = false;
        m.matrix.fromArray(data.poses[i][l]);
        group.add(m);
      });
      if (data.contacts) {
        const dot = new THREE.SphereGeometry(0.0025, 8, 6);
        const red = new THREE.MeshBasicMaterial({ color: 0x202020 });
        data.contacts[i].forEach(function (p) {
          const s = new THREE.Mesh(dot, red); s.position.set(p[0], p[1], p[2]); group.add(s);
        });
      }
      return group;
    }

    // frame the object and the first hand: camera on a diagonal, looking at the object's centre
    const first = handGroup(0, 1);
    first.traverse(function (m) { if (m.isMesh) m.matrixWorld.copy(m.matrix); });
    const box = new THREE.Box3().setFromObject(objectMesh);
    const reach = new THREE.Box3().setFromObject(first).union(box).getBoundingSphere(new THREE.Sphere());
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const radius = Math.max(reach.radius, 0.05) * 1.6;
    camera.position.set(sphere.center.x + radius * 1.2, sphere.center.y - radius * 1.6, sphere.center.z + radius);
    camera.up.set(0, 0, 1);
    camera.lookAt(sphere.center);
    const controls = new THREE.TrackballControls(camera, renderer.domElement);
    controls.target.copy(sphere.center);
    controls.rotateSpeed = 2.0; controls.staticMoving = true;

    let current = 0, shown = [];
    function render() { light.position.copy(camera.position); renderer.render(scene, camera); }
    function resize() {
      const w = Math.max(view.clientWidth, 50), h = Math.max(view.clientHeight, 50);
      renderer.setSize(w, h); camera.aspect = w / h; camera.updateProjectionMatrix();
      controls.handleResize(); render();
    }
    function label(i) {
      const parts = ["grasp " + i + " of " + count];
      Object.keys(results).forEach(function (k) {
        const v = results[k][i];
        parts.push(k + ": " + (typeof v === "number" ? (Number.isInteger(v) ? v : v.toFixed(3)) : v));
      });
      return parts.join("\n");
    }
    function select(i) {
      current = (i + count) % count;
      shown.forEach(function (g) { scene.remove(g); });
      shown = [];
      if (document.getElementById("all").checked && success) {
        for (let k = 0; k < count; k++) if (success[k]) shown.push(handGroup(k, k === current ? 1 : 0.35));
        if (!success[current]) shown.push(handGroup(current, 1));
      } else {
        shown.push(handGroup(current, 1));
      }
      shown.forEach(function (g) { scene.add(g); });
      document.getElementById("current").textContent = label(current);
      document.querySelectorAll("tr.grasp").forEach(function (row) {
        row.classList.toggle("selected", Number(row.dataset.index) === current);
      });
      render();
    }

    document.getElementById("title").textContent = data.title;
    document.title = data.title;
    let summary = count + " grasps, hand " + data.hand;
    if (success) {
      const passed = success.filter(Boolean).length;
      summary += "; " + passed + " pass the judge (" + (100 * passed / count).toFixed(1) + " %)";
    }
    document.getElementById("summary").textContent = summary;
    const table = document.getElementById("list");
    const head = table.insertRow();
    ["#", "judge", "pen. mm"].forEach(function (t) { const th = document.createElement("th"); th.textContent = t; head.appendChild(th); });
    for (let i = 0; i < count; i++) {
      const row = table.insertRow();
      row.className = "grasp"; row.dataset.index = i;
      row.insertCell().textContent = i;
      const verdict = row.insertCell();
      if (success) { verdict.textContent = success[i] ? "pass" : "fail"; verdict.className = success[i] ? "pass" : "fail"; }
      else verdict.textContent = "-";
      row.insertCell().textContent = pen && pen[i] !== null ? pen[i].toFixed(1) : "-";
      row.addEventListener("click", function () { select(i); });
    }
    document.getElementById("prev").onclick = function () { select(current - 1); };
    document.getElementById("next").onclick = function () { select(current + 1); };
    document.getElementById("all").onchange = function () { select(current); };
    document.addEventListener("keydown", function (e) {
      if (e.key === "ArrowRight" || e.key === "ArrowDown") { select(current + 1); e.preventDefault(); }
      if (e.key === "ArrowLeft" || e.key === "ArrowUp") { select(current - 1); e.preventDefault(); }
    });
    controls.addEventListener("change", render);
    window.addEventListener("resize", resize);
    (function animate() { requestAnimationFrame(animate); controls.update(); })();
    resize();
    select(0);
    if (document.body.dataset.status !== "error") document.body.dataset.status = "ready";
  } catch (e) {
    fail(String(e && e.stack || e));
  }
})();
"""
