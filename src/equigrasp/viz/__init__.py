"""Pictures of hands, objects and grasps."""

from equigrasp.viz.picture import draw_scene

__all__ = ["draw_scene"]
