"""Static pictures with matplotlib (Agg): meshes drawn as shaded triangles, no GPU or display."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from equigrasp._io import atomic_path

# one colour per drawn mesh group
OBJECT_COLOUR = (0.85, 0.55, 0.25)
HAND_COLOUR = (0.55, 0.65, 0.80)
LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _shaded(mesh: trimesh.Trimesh, colour: Sequence[float]) -> np.ndarray:
    """(F, 4) RGBA per face, Lambert-shaded by a fixed light so shapes read without a renderer."""
    lambert = np.abs(mesh.face_normals @ LIGHT)
    shade = 0.35 + 0.65 * lambert
    rgb = np.clip(np.asarray(colour)[None] * shade[:, None], 0, 1)
    return np.concatenate([rgb, np.ones((len(rgb), 1))], axis=1)


def _bounds(groups) -> tuple[np.ndarray, float]:
    everything = np.concatenate([m.vertices for m, _ in groups])
    centre = (everything.max(0) + everything.min(0)) / 2
    return centre, float((everything.max(0) - everything.min(0)).max() / 2 * 1.05)


def _draw(ax, groups, centre: np.ndarray, half: float, elev: float, azim: float) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    for mesh, colour in groups:
        # mplot3d does not clip: drop triangles that leave the box (a forearm, say)
        inside = (np.abs(mesh.triangles - centre).max(axis=(1, 2)) <= half)
        if inside.any():
            ax.add_collection3d(Poly3DCollection(mesh.triangles[inside], facecolors=_shaded(mesh, colour)[inside],
                                                 edgecolors="none", linewidths=0))
    for axis, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(centre[axis] - half, centre[axis] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.tick_params(labelsize=6)


def _save(fig, path: str | os.PathLike) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def draw_scene(path: str | os.PathLike, object_mesh: trimesh.Trimesh,
               hand_meshes: Sequence[trimesh.Trimesh], *, title: str,
               views: Sequence[tuple[float, float]] = ((20, -60), (20, 30), (80, -90))) -> Path:
    """Write a PNG with the object and the hand meshes (all in one frame, metres) from ``views``
    ((elevation, azimuth) in degrees). Written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = [(object_mesh, OBJECT_COLOUR)] + [(m, HAND_COLOUR) for m in hand_meshes]
    centre, half = _bounds(groups)
    fig = Figure(figsize=(4.2 * len(views), 4.6), dpi=110)  # no pyplot: no global backend state
    FigureCanvasAgg(fig)
    for i, (elev, azim) in enumerate(views):
        _draw(fig.add_subplot(1, len(views), i + 1, projection="3d"), groups, centre, half, elev, azim)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def draw_grasps(path: str | os.PathLike, object_mesh: trimesh.Trimesh,
                hands: Sequence[Sequence[trimesh.Trimesh]], captions: Sequence[str], *, title: str,
                view: tuple[float, float] = (25, -60), reach: float = 0.09) -> Path:
    """Write a PNG with one panel per grasp: the object and that grasp's hand meshes (object
    frame, metres) within ``reach`` (m) of the object's bounding box, all panels at the same
    scale and view. Written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not hands or len(hands) != len(captions):
        raise ValueError(f"draw_grasps needs one caption per grasp and at least one grasp, "
                         f"got {len(hands)} grasps and {len(captions)} captions")
    centre, half = _bounds([(object_mesh, None)])
    half += reach  # the object and what of the hands is within ``reach`` of it
    fig = Figure(figsize=(4.2 * len(hands), 4.6), dpi=110)
    FigureCanvasAgg(fig)
    for i, (meshes, caption) in enumerate(zip(hands, captions, strict=True)):
        ax = fig.add_subplot(1, len(hands), i + 1, projection="3d")
        _draw(ax, [(object_mesh, OBJECT_COLOUR)] + [(m, HAND_COLOUR) for m in meshes], centre, half, *view)
        ax.set_title(caption, fontsize=9)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)
