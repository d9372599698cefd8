"""Objects: closed meshes in metres, built-in sets, surface samples, SDF queries, depth camera.

>>> import torch
>>> from equigrasp.objects import load_object, object_set
>>> obj = load_object(object_set("primitives")[0])
>>> points, normals = obj.sample_surface(1024, generator=torch.Generator().manual_seed(0))
"""

from equigrasp.objects.camera import DepthCamera, backproject, render_depth
from equigrasp.objects.decompose import DecompositionParams, cache_dir
from equigrasp.objects.model import ObjectModel
from equigrasp.objects.sets import (
    DEFAULT_SET,
    OBJECT_SETS,
    ObjectSet,
    get_object_set,
    load_object,
    object_extents,
    object_set,
    object_set_names,
    object_sizes,
    scaled_object_id,
    split_scale,
)

__all__ = [
    "DEFAULT_SET",
    "OBJECT_SETS",
    "DecompositionParams",
    "DepthCamera",
    "ObjectModel",
    "ObjectSet",
    "backproject",
    "cache_dir",
    "get_object_set",
    "load_object",
    "object_extents",
    "object_set",
    "object_set_names",
    "object_sizes",
    "render_depth",
    "scaled_object_id",
    "split_scale",
]
