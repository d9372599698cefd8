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


def draw_scene(path: str | os.PathLike, object_mesh: trimesh.Trimesh,
               hand_meshes: Sequence[trimesh.Trimesh], *, title: str,
               views: Sequence[tuple[float, float]] = ((20, -60), (20, 30), (80, -90))) -> Path:
    """Write a PNG with the object and the hand meshes (all in one frame, metres) from ``views``
    ((elevation, azimuth) in degrees). Written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    groups = [(object_mesh, OBJECT_COLOUR)] + [(m, HAND_COLOUR) for m in hand_meshes]
    everything = np.concatenate([m.vertices for m, _ in groups])
    centre = (everything.max(0) + everything.min(0)) / 2
    half = (everything.max(0) - everything.min(0)).max() / 2 * 1.05

    fig = Figure(figsize=(4.2 * len(views), 4.6), dpi=110)  # no pyplot: no global backend state
    FigureCanvasAgg(fig)
    for i, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), i + 1, projection="3d")
        for mesh, colour in groups:
            poly = Poly3DCollection(mesh.triangles, facecolors=_shaded(mesh, colour),
                                    edgecolors="none", linewidths=0)
            ax.add_collection3d(poly)
        for axis, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
            setter(centre[axis] - half, centre[axis] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)
