"""equigrasp: learned grasp generation for dexterous hands and parallel-jaw grippers, on a CPU.

>>> import equigrasp as eg
>>> model = eg.load("geodexgrasp-shadow")                 # the shipped ShadowHand model
>>> cloud = eg.cloud("primitives/cylinder_r030_h120")     # (1024, 6) points + normals, metres
>>> grasps = model.sample(cloud, n=64)                    # a Grasp: rotation (64, 3, 3), ...
>>> report = eg.judge(grasps, "primitives/cylinder_r030_h120")
>>> report.summary["success_rate"], report.objects[0].per_grasp["success"][:4]
"""

__version__ = "0.1.0"


def load(name_or_path):
    """A grasp generator from a shipped model name or a saved folder (:func:`equigrasp.pretrained.load`).

    Its ``sample(cloud, n, *, generator=None)`` takes an (N, 6) cloud (points in metres + outward
    unit normals) and returns a :class:`~equigrasp.grasp.Grasp` of ``n`` grasps in the cloud's frame."""
    from equigrasp.pretrained import load as _load

    return _load(name_or_path)


def cloud(source, points: int = 1024, *, seed: int = 0, units: str = "auto"):
    """(points, 6) float32 points (m) + outward unit normals of an object id, a mesh, a point cloud
    file, or an (N, 3) / (N, 6) array (:mod:`equigrasp.objects.inputs` says what is read and how)."""
    import numpy as np
    import torch

    from equigrasp.objects.inputs import cloud_input, load_input

    generator = torch.Generator().manual_seed(seed)
    if isinstance(source, (np.ndarray, torch.Tensor)):
        array = np.asarray(source, dtype=np.float64)
        normals = array[:, 3:] if array.ndim == 2 and array.shape[1] == 6 else None
        return cloud_input(array[:, :3] if normals is not None else array, normals, name="array", points=points,
                           generator=generator, units=units).cloud
    return load_input(source, points=points, generator=generator, units=units).cloud


def judge(grasps, obj, *, preset: str = "default"):
    """Judge ``grasps`` (one object's :class:`~equigrasp.grasp.Grasp`) on ``obj`` (an object id,
    a mesh path or an ObjectModel) in the MuJoCo shake test and compute every metric.

    Returns an :class:`~equigrasp.eval.Report`: ``summary`` (success rate, penetration mm,
    diversity, Q1, ...) and ``objects[0].per_grasp`` (``success``, ``penetration_mm``, ...)."""
    from equigrasp.api import judge as _judge

    return _judge(grasps, obj, preset=preset)
