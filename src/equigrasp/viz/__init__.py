"""Pictures of hands, objects and grasps (PNG with matplotlib; an offline HTML viewer)."""

from equigrasp.viz.picture import draw_grasps, draw_scene

__all__ = ["draw_grasps", "draw_scene"]
