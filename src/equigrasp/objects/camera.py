"""A virtual pinhole depth camera: render an object's depth image and back-project it.

Conventions (OpenCV): the camera frame has +z forward (the optical axis), +x right and +y down
in the image. Pixel (u, v) is column u, row v; integer coordinates are pixel centres, so the
ray of pixel (u, v) has direction ((u - cx) / fx, (v - cy) / fy, 1) in the camera frame. Depth is
the z coordinate in the camera frame (not the ray length), in metres; 0 marks pixels whose ray
misses the object. ``T_world_camera`` (4, 4) maps camera coordinates to world coordinates. The
object sits in the world at ``T_world_object`` (identity by default, i.e. world = object frame).

Depth is rendered by a vectorised z-buffer rasteriser (numpy): each triangle covers the pixel
centres inside its projection (inclusive edge test, so shared edges leave no cracks) and the
depth at a pixel is the exact intersection of the pixel ray with the triangle's plane. The whole
object must lie in front of the camera (z > 1 mm in the camera frame); a triangle that crosses
that plane raises an error. About 5 ms for 160 x 120 on a 10k-face mesh. (libigl's AABB ray
queries were tried first and miss a few per cent of front-face hits near triangle edges.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require_int
from equigrasp.geometry.so3 import require_generator
from equigrasp.objects.model import ObjectModel

NEAR_M = 1e-3
_PAIRS_PER_CHUNK = 1_000_000


@dataclasses.dataclass(frozen=True)
class DepthCamera:
    """Pinhole intrinsics (pixels) and pose ``T_world_camera`` (4, 4), OpenCV axes."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    T_world_camera: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise InvalidInputError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        require_int(self.width, "width (pixels)")
        require_int(self.height, "height (pixels)")
        pose = np.asarray(self.T_world_camera, dtype=np.float64)
        rotation = pose[:3, :3] if pose.shape == (4, 4) else None
        if rotation is None or not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or not np.allclose(
            pose[3], [0, 0, 0, 1]
        ) or np.linalg.det(rotation) < 0:
            raise InvalidInputError(
                "T_world_camera must be a (4, 4) rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)"
            )
        object.__setattr__(self, "T_world_camera", pose)

    @classmethod
    def look_at(
        cls,
        eye: np.ndarray,
        target: np.ndarray = (0.0, 0.0, 0.0),
        up: np.ndarray = (0.0, 0.0, 1.0),
        *,
        width: int = 160,
        height: int = 120,
        fov_y_deg: float = 45.0,
    ) -> DepthCamera:
        """A camera at ``eye`` (world, m) looking at ``target``, image +y pointing away from ``up``."""
        eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
        forward = target - eye
        if np.linalg.norm(forward) < 1e-9:
            raise InvalidInputError("look_at: eye and target coincide; move the camera away from the target")
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, up)
        if np.linalg.norm(x) < 1e-9:
            raise InvalidInputError("look_at: up is parallel to the viewing direction; pass another up vector")
        x /= np.linalg.norm(x)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        pose[:3, 3] = eye
        f = 0.5 * height / np.tan(np.radians(fov_y_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height, pose)

    @property
    def position(self) -> np.ndarray:
        """(3,) optical centre in the world frame (m)."""
        return self.T_world_camera[:3, 3].copy()

    def pixel_rays(self) -> np.ndarray:
        """(H * W, 3) ray directions in the camera frame, z component 1, row-major (v, u)."""
        v, u = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        x = (u.reshape(-1) - self.cx) / self.fx
        y = (v.reshape(-1) - self.cy) / self.fy
        return np.column_stack([x, y, np.ones_like(x)])


def render_depth(
    obj: ObjectModel,
    camera: DepthCamera,
    *,
    T_world_object: np.ndarray | None = None,
    noise_std: float = 0.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """(H, W) float32 depth image (m, camera z) of ``obj``; 0 where no ray hits.

    Args:
        obj: the object, placed in the world at ``T_world_object`` (4, 4; identity if None).
        camera: intrinsics and ``T_world_camera``.
        noise_std: standard deviation (m) of Gaussian noise added to hit pixels.
        generator: torch generator for the noise; required when ``noise_std > 0`` (no global
            RNG). ``None`` is allowed only for a noise-free render, which draws nothing.
    """
    if noise_std < 0:
        raise InvalidInputError(f"noise_std must be >= 0, got {noise_std}")
    if noise_std > 0:
        require_generator(generator, f"render_depth with noise_std={noise_std}")
    T_world_object = np.eye(4) if T_world_object is None else np.asarray(T_world_object, dtype=np.float64)
    if T_world_object.shape != (4, 4):
        raise InvalidInputError(f"T_world_object must be a (4, 4) transform, got shape {T_world_object.shape}")
    T_camera_object = np.linalg.inv(camera.T_world_camera) @ T_world_object
    vertices = np.asarray(obj.mesh.vertices) @ T_camera_object[:3, :3].T + T_camera_object[:3, 3]
    depth = rasterise_depth(vertices, np.asarray(obj.mesh.faces), camera).reshape(camera.height, camera.width)
    depth = torch.from_numpy(depth).to(torch.float32)
    if noise_std > 0:
        hit = depth > 0
        noise = torch.randn(depth.shape, generator=generator, device=generator.device).cpu() * noise_std
        depth = torch.where(hit, torch.clamp(depth + noise, min=1e-6), depth)
    return depth


def rasterise_depth(vertices: np.ndarray, faces: np.ndarray, camera: DepthCamera) -> np.ndarray:
    """(H * W,) depth (camera z, m; 0 = empty) of a mesh given in the camera frame.

    Args:
        vertices: (V, 3) in the camera frame (m). faces: (F, 3) vertex indices.
    """
    z = vertices[:, 2]
    corner_z = z[faces]
    in_front = (corner_z > NEAR_M).all(axis=1)
    crossing = ~in_front & (corner_z > NEAR_M).any(axis=1)
    if crossing.any():
        raise InvalidInputError(
            f"{int(crossing.sum())} triangles cross the plane 1 mm in front of the camera (part of the object "
            "is beside or behind it); move the camera further from the object"
        )
    faces = faces[in_front]
    pixels = np.column_stack([camera.fx * vertices[:, 0], camera.fy * vertices[:, 1]]) / np.where(z > 0, z, 1.0)[:, None]
    pixels += (camera.cx, camera.cy)
    corners = pixels[faces]  # (T, 3, 2)
    lo = np.ceil(corners.min(axis=1)).astype(np.int64)
    hi = np.floor(corners.max(axis=1)).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, (camera.width - 1, camera.height - 1))
    visible = np.flatnonzero((lo <= hi).all(axis=1))
    plane_normal = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    plane_offset = np.einsum("ij,ij->i", plane_normal, vertices[faces[:, 0]])
    zbuffer = np.full(camera.width * camera.height, np.inf)
    counts = np.prod(hi[visible] - lo[visible] + 1, axis=1)
    for chunk in _chunks(counts, _PAIRS_PER_CHUNK):
        tri = np.repeat(visible[chunk], counts[chunk])
        start = np.repeat(np.cumsum(counts[chunk]) - counts[chunk], counts[chunk])
        k = np.arange(len(tri)) - start
        span = hi[tri, 0] - lo[tri, 0] + 1
        u = lo[tri, 0] + k % span
        v = lo[tri, 1] + k // span
        inside = _covers(corners[tri], u.astype(np.float64), v.astype(np.float64))
        tri, u, v = tri[inside], u[inside], v[inside]
        ray = np.column_stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(len(u))])
        denominator = np.einsum("ij,ij->i", plane_normal[tri], ray)
        ok = np.abs(denominator) > 1e-300
        depth = plane_offset[tri[ok]] / denominator[ok]
        np.minimum.at(zbuffer, v[ok] * camera.width + u[ok], depth)
    return np.where(np.isfinite(zbuffer) & (zbuffer > 0), zbuffer, 0.0)


def _covers(corners: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N,) bool: pixel centre (u, v) lies in the projected triangle (N, 3, 2), edges included."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    sign = np.sign(area)
    tolerance = 1e-9 * np.abs(area)
    inside = area != 0
    for p, q in ((a, b), (b, c), (c, a)):
        edge = (q[:, 0] - p[:, 0]) * (v - p[:, 1]) - (q[:, 1] - p[:, 1]) * (u - p[:, 0])
        inside &= sign * edge >= -tolerance
    return inside


def _chunks(counts: np.ndarray, budget: int):
    """Consecutive index ranges of ``counts`` whose sums stay near ``budget``."""
    ends = np.searchsorted(np.cumsum(counts), np.arange(budget, int(counts.sum()) + budget, budget), side="right")
    start = 0
    for end in np.unique(np.append(np.maximum(ends, 1), len(counts))):
        if end > start:
            yield np.arange(start, end)
            start = end


def backproject(depth: torch.Tensor, camera: DepthCamera) -> torch.Tensor:
    """(M, 3) world points (m) of the M pixels with depth > 0, row-major order.

    Args:
        depth: (H, W) depth image (m, camera z), as from :func:`render_depth`.
        camera: the camera that took it.
    """
    depth = torch.as_tensor(depth)
    if tuple(depth.shape) != (camera.height, camera.width):
        raise InvalidInputError(
            f"depth has shape {tuple(depth.shape)}, the camera expects ({camera.height}, {camera.width})"
        )
    z = depth.detach().to("cpu", torch.float64).reshape(-1).numpy()
    hit = z > 0
    points_camera = camera.pixel_rays()[hit] * z[hit, None]
    pose = camera.T_world_camera
    points_world = points_camera @ pose[:3, :3].T + pose[:3, 3]
    return torch.from_numpy(points_world).to(torch.float32)
