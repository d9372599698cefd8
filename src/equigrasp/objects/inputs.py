"""What a user hands ``equigrasp sample``: an object id, a mesh, a point cloud or a depth image.

:func:`load_input` turns any of them into the oriented cloud a model samples from, ``(N, 6)``
points + outward unit normals in metres, in the input's own frame (the camera frame for a depth
image), plus the mesh when there is one (the judge needs it).

- object ids of the built-in sets (``primitives/sphere_r040``), close names suggested;
- meshes: ``.obj .stl .ply .glb .gltf .off`` (a ``.ply`` without faces is a point cloud);
- point clouds: ``.ply``, ``.npy`` ((N, 3) or (N, 6) with normals), ``.npz`` (``points`` and
  optionally ``normals``), ``.pcd`` (ASCII or binary; ``x y z`` and optionally
  ``normal_x normal_y normal_z``);
- depth images: ``.png`` or ``.npy`` (integer values read as millimetres, floats as metres,
  unless ``depth_scale`` says otherwise) with a camera-intrinsics JSON (``fx fy cx cy``, or ``K`` as 3 x 3, and
  optionally ``depth_scale``: raw units per metre) and an optional mask image (non-zero = object).

Clouds without normals get them from a PCA of each point's 16 nearest neighbours, turned toward
the camera (depth images) or away from the cloud's centroid (clouds; right for convex-ish objects,
wrong in deep concavities: give normals when you have them).

The model's cloud (``points``) has 16 to :data:`MAX_SAMPLE_POINTS` points, checked before any is
drawn (models see a few thousand: a larger cloud only costs memory).

Units: ``"auto"`` reads anything more than 2 m across as millimetres (no object a hand grasps is
that big) and says so; ``"m"`` / ``"mm"`` / ``"cm"`` are taken as given, and an object that then
measures more than 2 m or less than 5 mm is refused with the likely fix.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
from pathlib import Path

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, UnknownNameError, require

MESH_ONLY = (".obj", ".stl", ".glb", ".gltf", ".off")
CLOUD_SUFFIXES = (".ply", ".npy", ".npz", ".pcd")
DEPTH_SUFFIXES = (".png", ".npy")
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UNITS_NAMES = ("auto", *UNITS)
UNITS_HELP = "units of a mesh or cloud file: auto (over 2 m across reads as mm), m, cm, mm (auto)"
MIN_POINTS = 128
MAX_POINTS = 5_000_000
MIN_SAMPLE_POINTS = 16
MAX_SAMPLE_POINTS = 1_000_000
LARGEST_OBJECT_M = 2.0
SMALLEST_OBJECT_M = 0.005
NORMAL_NEIGHBOURS = 16


@dataclasses.dataclass(frozen=True)
class ObjectInput:
    """An object as the model sees it.

    Attributes:
        name: the object id, or ``file/<stem>`` for files.
        cloud: (N, 6) float32 points (m) + outward unit normals, in the input's frame.
        object: the :class:`~equigrasp.objects.ObjectModel` when the input has a mesh, else None.
        kind: ``"object"``, ``"mesh"``, ``"cloud"`` or ``"depth"``.
        notes: what was inferred (units, normals), to tell the user.
    """

    name: str
    cloud: torch.Tensor
    object: object | None
    kind: str
    notes: tuple[str, ...] = ()


def load_input(ref: str | os.PathLike | None, *, points: int, generator: torch.Generator, units: str = "auto",
               intrinsics: str | os.PathLike | None = None, mask: str | os.PathLike | None = None) -> ObjectInput:
    """Read ``ref`` (see the module) into an :class:`ObjectInput` with a ``points``-point cloud."""
    require(units == "auto" or units in UNITS, f"--units must be auto, {', '.join(UNITS)}; got {units!r}")
    check_points(points)
    if ref is None or not _looks_like_path(ref):
        return builtin_input(ref, points=points, generator=generator)
    path = Path(ref)
    if not path.is_file():
        raise InvalidInputError(f"{path} does not exist; check the path (or give a built-in object id)")
    suffix = path.suffix.lower()
    if intrinsics is not None or suffix == ".png":
        require(suffix in DEPTH_SUFFIXES, f"a depth image must be .png or .npy, got {path.name}")
        require(units in ("auto", "m"), f"--units does not apply to depth images ({path.name}); the intrinsics' "
                                        "depth_scale says what a depth unit is")
        require(intrinsics is not None, f"{path.name} is read as a depth image: pass --intrinsics camera.json "
                                        "(fx, fy, cx, cy)")
        xyz, scale_note = _depth_points(path, Path(intrinsics), None if mask is None else Path(mask))
        return _cloud_input(path, xyz, None, points, generator, units, "depth", [scale_note])
    require(mask is None, "--mask goes with a depth image and --intrinsics")
    if suffix in MESH_ONLY or (suffix == ".ply" and _ply_has_faces(path)):
        return _mesh_input(path, points, generator, units)
    if suffix in CLOUD_SUFFIXES:
        xyz, normals = _read_cloud(path)
        return _cloud_input(path, xyz, normals, points, generator, units, "cloud", [])
    raise InvalidInputError(f"{path.name}: unsupported file type {suffix!r}; give a mesh ({', '.join(MESH_ONLY)}, .ply), "
                            f"a point cloud ({', '.join(CLOUD_SUFFIXES)}) or a depth image (.png/.npy with --intrinsics)")


def check_points(points: object, minimum: int = MIN_SAMPLE_POINTS) -> int:
    """``points`` if it is a cloud size from ``minimum`` (a model's need) to :data:`MAX_SAMPLE_POINTS`,
    else a clear error (raised before anything is allocated)."""
    whose = " for this model" if minimum > MIN_SAMPLE_POINTS else ""
    require(isinstance(points, int) and not isinstance(points, bool) and points >= minimum,
            f"--points must be at least {minimum}{whose}, got {points!r}")
    require(points <= MAX_SAMPLE_POINTS, f"--points is at most {MAX_SAMPLE_POINTS:,} (a model sees a few thousand; "
                                         f"more only costs memory), got {points:,}; pass fewer")
    return points


def default_object_id() -> str:
    """The default object: a bottle-sized cylinder (radius 30 mm, height 120 mm)."""
    from equigrasp.objects import object_set

    ids = object_set("primitives")
    preferred = "primitives/cylinder_r030_h120"
    return preferred if preferred in ids else ids[0]


def resolve_object(object_ref, units: str = "m"):
    """An :class:`~equigrasp.objects.ObjectModel` of an object id of a built-in set, a path to a
    mesh file (in ``units``: :func:`file_object`), or an ObjectModel itself; None is
    :func:`default_object_id`. ``units`` applies to files only (object ids are in metres)."""
    from equigrasp.objects import ObjectModel, load_object

    if isinstance(object_ref, ObjectModel):
        return object_ref
    if object_ref is None:
        return load_object(default_object_id())
    if os.path.exists(object_ref):
        return file_object(object_ref, units)
    return load_object(object_ref)


def file_object(path: str | os.PathLike, units: str = "auto"):
    """The :class:`~equigrasp.objects.ObjectModel` of a mesh file read in ``units`` (``m``, ``cm``,
    ``mm``, or ``auto``: see the module), named ``file/<stem>``: the object ``equigrasp sample``
    grasps for that file with the same ``units``, so its grasps can be judged and exported."""
    from equigrasp.objects import ObjectModel
    from equigrasp.objects.validate import read_mesh_file

    require(units == "auto" or units in UNITS, f"--units must be auto, {', '.join(UNITS)}; got {units!r}")
    path = Path(path)
    if units != "auto":
        return ObjectModel.from_file(path, units=units)
    return _mesh_object(read_mesh_file(path), name=f"file/{path.stem}", units=units, label=path.name, notes=[])


def builtin_input(object_id: str | None, *, points: int, generator: torch.Generator) -> ObjectInput:
    """An :class:`ObjectInput` of a built-in object id only (never a file: for services)."""
    require(object_id is None or (isinstance(object_id, str) and not _looks_like_path(object_id)),
            f"{object_id!r} is not a built-in object id (like primitives/sphere_r040); send files' content instead")
    check_points(points)
    obj = _builtin(object_id)
    return ObjectInput(obj.name, _surface_cloud(obj, points, generator), obj, "object")


def mesh_from_arrays(vertices, faces, *, label: str = "mesh"):
    """A ``trimesh.Trimesh`` from (V, 3) vertices and (F, 3) vertex indices, checked first."""
    import trimesh

    try:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{label}: vertices and faces must be numeric arrays ({exc})") from None
    require(v.ndim == 2 and v.shape[1] == 3 and len(v) >= 4, f"{label}: vertices must be (V >= 4, 3), got {v.shape}")
    require(np.isfinite(v).all(), f"{label}: some vertices are NaN or infinite")
    require(f.ndim == 2 and f.shape[1] == 3 and len(f) >= 4 and np.issubdtype(f.dtype, np.integer),
            f"{label}: faces must be (F >= 4, 3) integer vertex indices, got {f.shape} of {f.dtype}")
    require(int(f.min()) >= 0 and int(f.max()) < len(v),
            f"{label}: face indices must lie in 0..{len(v) - 1}, got {int(f.min())}..{int(f.max())}")
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def _looks_like_path(ref) -> bool:
    text = str(ref)
    return isinstance(ref, os.PathLike) or os.path.exists(text) or Path(text).suffix.lower() in (
        *MESH_ONLY, *CLOUD_SUFFIXES, *DEPTH_SUFFIXES) or text.startswith((".", "/", "~"))


def _builtin(ref: str | None):
    from equigrasp.objects import OBJECT_SETS, load_object

    object_id = default_object_id() if ref is None else str(ref)
    try:
        return load_object(object_id)
    except UnknownNameError as exc:
        candidates = [i for s in OBJECT_SETS for i in _ids(s)]
        prefixed = [c for c in candidates if c.startswith(object_id)]
        close = (prefixed + [c for c in difflib.get_close_matches(object_id, candidates, n=3, cutoff=0.6)
                             if c not in prefixed])[:3]
        if not close:
            raise
        set_name = close[0].split("/")[0]
        raise UnknownNameError(f"no object {object_id!r}: did you mean {' or '.join(close)}? "
                               f"(`equigrasp objects --set {set_name}` lists the set)") from exc


def _ids(set_name: str) -> tuple[str, ...]:
    from equigrasp.objects import object_set

    try:
        return tuple(object_set(set_name))
    except Exception:  # a set whose extra is not installed has no names to suggest
        return ()


def _surface_cloud(obj, points: int, generator: torch.Generator) -> torch.Tensor:
    p, n = obj.sample_surface(points, generator=generator)
    return torch.cat([p.float(), torch.nn.functional.normalize(n.float(), dim=-1)], dim=1)


def _mesh_input(path: Path, points: int, generator: torch.Generator, units: str) -> ObjectInput:
    from equigrasp.objects.validate import read_mesh_file

    return mesh_input(read_mesh_file(path), name=f"file/{path.stem}", label=path.name, points=points,
                      generator=generator, units=units)


def mesh_input(mesh, *, name: str, points: int, generator: torch.Generator, units: str = "auto",
               label: str | None = None) -> ObjectInput:
    """An :class:`ObjectInput` from a triangle mesh in ``units`` (``auto``: see the module),
    repaired and checked as :class:`~equigrasp.objects.ObjectModel` does; ``label`` names it in errors."""
    label = label or name
    notes: list[str] = []
    obj = _mesh_object(mesh, name=name, units=units, label=label, notes=notes)
    return ObjectInput(obj.name, _surface_cloud(obj, points, generator), obj, "mesh", tuple(notes))


def _mesh_object(mesh, *, name: str, units: str, label: str, notes: list[str]):
    """The ObjectModel of a triangle mesh in ``units`` (``auto`` adds its guess to ``notes``)."""
    from equigrasp.objects import ObjectModel

    require(len(mesh.vertices) > 0 and len(mesh.faces) > 0, f"{label} has no triangles; give a triangle mesh")
    extent = float(np.ptp(np.asarray(mesh.vertices), axis=0).max())
    if units == "auto":
        units = _auto_units(extent, notes, label)
    _check_size(extent, units, label)
    mesh = mesh.copy()
    mesh.apply_scale(UNITS[units])
    return ObjectModel.from_trimesh(mesh, name)


def _auto_units(extent: float, notes: list[str], label: str) -> str:
    if extent > LARGEST_OBJECT_M and SMALLEST_OBJECT_M <= extent / 1000 <= LARGEST_OBJECT_M:
        notes.append(f"units: millimetres (auto: {label} is {extent:.0f} units across; pass --units m to refuse)")
        return "mm"
    return "m"


def _check_size(extent: float, units: str, label: str) -> None:
    metres = extent * UNITS[units]
    if metres > LARGEST_OBJECT_M:
        raise InvalidInputError(f"{label} is {metres:.1f} m across in {units}: that looks like millimetres; "
                                "pass --units mm (or mask the object out of a larger scene)")
    if metres < SMALLEST_OBJECT_M:
        raise InvalidInputError(f"{label} is {1000 * metres:.2f} mm across in {units}: too small for a hand; "
                                "check --units (m, cm, mm)")


def _ply_has_faces(path: Path) -> bool:
    with open(path, "rb") as f:
        header = f.read(4096).split(b"end_header")[0]
    for line in header.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return int(parts[2]) > 0
    return False


def _read_cloud(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False)
            require(data.ndim == 2 and data.shape[1] in (3, 6),
                    f"{path.name} holds an array of shape {data.shape}; a cloud is (N, 3) or (N, 6) "
                    "(a 2-D depth image needs --intrinsics)")
            return data[:, :3], (data[:, 3:] if data.shape[1] == 6 else None)
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                require("points" in z, f"{path.name} has arrays {sorted(z.files)}; a cloud needs 'points' (N, 3) "
                                       "and optionally 'normals'")
                return z["points"], (z["normals"] if "normals" in z else None)
        if suffix == ".pcd":
            return read_pcd(path)
        import trimesh

        cloud = trimesh.load(str(path), process=False)
        vertices = np.asarray(getattr(cloud, "vertices", np.zeros((0, 3))))
        raw = getattr(cloud, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
        # binary PLY: a structured array; ASCII PLY: a dict of columns
        names = set(raw) if isinstance(raw, dict) else set(getattr(getattr(raw, "dtype", None), "names", None) or ())
        if {"nx", "ny", "nz"} <= names:
            return vertices, np.stack([np.asarray(raw[k], np.float64).reshape(-1) for k in ("nx", "ny", "nz")], axis=1)
        return vertices, None
    except InvalidInputError:
        raise
    except Exception as exc:  # numpy, zipfile and trimesh raise many types on corrupt files
        raise InvalidInputError(f"cannot read point cloud {path.name} ({type(exc).__name__}: {exc}); "
                                "the file is corrupt or not a point cloud") from None


def read_pcd(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3) points and optional (N, 3) normals of a PCD file (ASCII or binary, not compressed)."""
    raw = Path(path).read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.index(b"\n", offset)
        line = raw[offset:end].decode("ascii").strip()
        offset = end + 1
        if line and not line.startswith("#"):
            key, *values = line.split()
            header[key.upper()] = values
            if key.upper() == "DATA":
                break
    fields, sizes, types = header["FIELDS"], header["SIZE"], header["TYPE"]
    counts = header.get("COUNT", ["1"] * len(fields))
    n = int(header["POINTS"][0])
    kind = header["DATA"][0].lower()
    require(kind in ("ascii", "binary"), f"{Path(path).name} is PCD '{kind}'; re-save it as ascii or binary")
    fields = [f if f != "_" else f"_pad{i}" for i, f in enumerate(fields)]  # PCL's "_" padding fields
    codes = {("F", "4"): "<f4", ("F", "8"): "<f8", ("U", "1"): "u1", ("U", "2"): "<u2", ("U", "4"): "<u4",
             ("I", "1"): "i1", ("I", "2"): "<i2", ("I", "4"): "<i4"}
    try:
        columns = [(name, codes[(t, s)]) for f, s, t, c in zip(fields, sizes, types, counts, strict=True)
                   for name in ([f] if c == "1" else [f"{f}_{i}" for i in range(int(c))])]
    except KeyError as exc:
        raise InvalidInputError(f"{Path(path).name}: PCD field type {exc} is not supported") from None
    names = [name for name, _ in columns]
    dtype = np.dtype(columns)
    if kind == "ascii":
        table = np.loadtxt(raw[offset:].decode("ascii").splitlines(), ndmin=2)[:n]
        data = np.zeros(len(table), dtype)
        for i, name in enumerate(names):
            data[name] = table[:, i]
    else:
        data = np.frombuffer(raw, dtype, count=n, offset=offset)
    require({"x", "y", "z"} <= set(names), f"{Path(path).name} has fields {fields}; a cloud needs x y z")
    xyz = np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)
    normals = None
    if {"normal_x", "normal_y", "normal_z"} <= set(names):
        normals = np.stack([data["normal_x"], data["normal_y"], data["normal_z"]], axis=1).astype(np.float64)
    return xyz, normals


def camera_intrinsics(path: Path) -> tuple[float, float, float, float, float | None]:
    """(fx, fy, cx, cy, depth_scale or None) from an intrinsics JSON."""
    try:
        data = json.loads(path.read_text())
        if "K" in data:
            K = np.asarray(data["K"], float).reshape(3, 3)
            fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        else:
            fx, fy, cx, cy = (_number(data[k], k, path) for k in ("fx", "fy", "cx", "cy"))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"cannot read camera intrinsics {path.name} ({type(exc).__name__}: {exc}); "
                                'write {"fx": ..., "fy": ..., "cx": ..., "cy": ...} (pixels) or {"K": 3x3}') from None
    require(fx > 0 and fy > 0, f"{path.name}: focal lengths must be positive pixels, got fx={fx}, fy={fy}")
    scale = data.get("depth_scale")
    require(scale is None or (isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0),
            f"{path.name}: depth_scale must be a positive number of raw depth units per metre (1000 for mm), got {scale!r}")
    return float(fx), float(fy), float(cx), float(cy), None if scale is None else float(scale)


def _number(value, key: str, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InvalidInputError(f"{path.name}: {key} must be a number of pixels, got {value!r}")
    return float(value)


def _depth_points(path: Path, intrinsics: Path, mask: Path | None) -> tuple[np.ndarray, str]:
    from PIL import Image

    fx, fy, cx, cy, scale = camera_intrinsics(intrinsics)
    try:
        depth = np.load(path, allow_pickle=False) if path.suffix.lower() == ".npy" else np.asarray(Image.open(path))
    except Exception as exc:
        raise InvalidInputError(f"cannot read depth image {path.name} ({type(exc).__name__}: {exc})") from None
    require(depth.ndim == 2, f"depth image {path.name} has shape {depth.shape}; it must be one channel (H, W)")
    if scale is None:
        scale = 1000.0 if np.issubdtype(depth.dtype, np.integer) else 1.0
    note = f"depth: {path.name} read as {'millimetres' if scale == 1000 else f'1/{scale:g} m'} per unit"
    z = depth.astype(np.float64) / scale
    valid = np.isfinite(z) & (z > 0)
    if mask is not None:
        try:
            m = np.asarray(Image.open(mask)) if mask.suffix.lower() != ".npy" else np.load(mask, allow_pickle=False)
        except Exception as exc:
            raise InvalidInputError(f"cannot read mask {mask.name} ({type(exc).__name__}: {exc})") from None
        require(m.ndim in (2, 3), f"mask {mask.name} has shape {m.shape}; it must be an (H, W) image")
        m = m != 0 if m.ndim == 2 else (m[..., :3] != 0).any(axis=-1)  # any colour channel (alpha ignored)
        require(m.shape == depth.shape, f"mask {mask.name} is {m.shape[1]} x {m.shape[0]} pixels, the depth image "
                                        f"{depth.shape[1]} x {depth.shape[0]}; they must match")
        valid &= m
    from equigrasp.objects.camera import DepthCamera, backproject

    camera = DepthCamera(fx, fy, cx, cy, int(depth.shape[1]), int(depth.shape[0]))  # camera frame = output frame
    return backproject(torch.from_numpy(np.where(valid, z, 0.0)), camera).double().numpy(), note


def _cloud_input(path: Path, xyz, normals, points: int, generator: torch.Generator, units: str, kind: str,
                 notes: list[str]) -> ObjectInput:
    return cloud_input(xyz, normals, name=f"file/{path.stem}", label=path.name, points=points, generator=generator,
                       units=units, kind=kind, notes=notes)


def cloud_input(xyz, normals=None, *, name: str, points: int, generator: torch.Generator, units: str = "auto",
                kind: str = "cloud", label: str | None = None, notes: list[str] | tuple[str, ...] = ()) -> ObjectInput:
    """An :class:`ObjectInput` from (N, 3) points in ``units`` and optional (N, 3) normals: checked
    (finite, 128 to 5M points, a hand-sized object), subsampled to ``points`` and given normals
    when it has none (see the module). ``label`` names it in errors."""
    label, notes = label or name, list(notes)
    try:
        xyz = np.asarray(xyz, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{label}: the points are not a numeric (N, 3) array ({exc})") from None
    xyz = np.zeros((0, 3)) if xyz.size == 0 else xyz
    require(xyz.ndim == 2 and xyz.shape[1] == 3, f"{label}: points must be (N, 3), got shape {xyz.shape}")
    count = len(xyz)
    require(count > 0, f"{label} has no points" + (" inside the mask with a valid depth" if kind == "depth" else ""))
    bad = ~np.isfinite(xyz).all(axis=1)
    require(not bad.any(), f"{label} has {int(bad.sum())} of {count} points with NaN or infinite coordinates; "
                           "drop them before sampling")
    require(count >= MIN_POINTS, f"{label} has {count} points; too sparse for a grasp: give at least {MIN_POINTS}")
    require(count <= MAX_POINTS, f"{label} has {count:,} points; downsample it to at most {MAX_POINTS:,}")
    extent = float(np.ptp(xyz, axis=0).max())
    if units == "auto":
        units = _auto_units(extent, notes, label) if kind == "cloud" else "m"
    _check_size(extent, units, label)
    xyz = xyz * UNITS[units]
    if normals is not None:
        try:
            normals = np.asarray(normals, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"{label}: the normals are not a numeric (N, 3) array ({exc})") from None
        require(normals.shape == (count, 3), f"{label}: normals have shape {normals.shape}, expected ({count}, 3)")
        require(np.isfinite(normals).all() and (np.linalg.norm(normals, axis=1) > 1e-9).all(),
                f"{label}'s normals are non-finite or zero for some points; fix or drop them")
    if len(xyz) > points:
        keep = torch.randperm(len(xyz), generator=generator)[:points].numpy()
        xyz, normals = xyz[keep], None if normals is None else normals[keep]
    if normals is None:
        normals = _estimated_normals(xyz, depth=kind == "depth")
        notes.append(f"normals: estimated from {NORMAL_NEIGHBOURS} neighbours, "
                     + ("toward the camera" if kind == "depth" else "made consistent over the surface, outward"))
    cloud = torch.from_numpy(np.concatenate([xyz, normals / np.linalg.norm(normals, axis=1, keepdims=True)], 1))
    return ObjectInput(name, cloud.float(), None, kind, tuple(notes))


def _estimated_normals(xyz: np.ndarray, *, depth: bool) -> np.ndarray:
    """(N, 3) normals by :func:`equigrasp.geometry.estimate_normals`: a depth image's turned
    toward the camera (the origin of its frame), anything else's made consistent over the surface
    and outward (MST propagation, not merely away from the centroid: right on concave objects)."""
    from equigrasp.geometry import estimate_normals

    k = max(3, min(NORMAL_NEIGHBOURS, len(xyz)))
    points = torch.from_numpy(np.ascontiguousarray(xyz, dtype=np.float64))
    if depth:
        return estimate_normals(points, k, orient="viewpoint", viewpoint=torch.zeros(3, dtype=torch.float64)).numpy()
    return estimate_normals(points, k, orient="outward").numpy()
