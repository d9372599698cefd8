"""The contract every grasp method satisfies, and the oracle baseline that returns known grasps.

A method is a :class:`GraspGenerator`. Anything that evaluates, serves or benchmarks takes a
:class:`GraspSampler` (what only samples: every generator, the synthesiser, a refined generator),
so every method is measured the same way (``equigrasp.eval.evaluate``). The protocol is
structural (:class:`typing.Protocol`): a class satisfies it by having these members, without
inheriting from anything; ``isinstance(obj, GraspGenerator)`` checks the members' presence.

Point clouds handed to :meth:`GraspGenerator.sample` are ``(N, 3)`` surface points in the
object frame (m), or ``(N, 6)`` with unit outward normals in the last three columns. The
returned :class:`~equigrasp.grasp.Grasp` is in the same object frame.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import torch

from equigrasp._io import atomic_write
from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.pointcloud import check_cloud
from equigrasp.grasp import Grasp

CONFIG_FILE = "config.json"


@runtime_checkable
class GraspSampler(Protocol):
    """Anything that samples grasps for a cloud: what evaluation, serving and benchmarks take.

    Members:
        sample(cloud, n, *, generator) -> Grasp: ``n`` grasps for the object seen as ``cloud``
            ((N, 3) points or (N, 6) points + normals, object frame, m). Every random draw uses
            ``generator`` (a :class:`torch.Generator`), so the same generator state gives the
            same grasps. An equivariant method returns, for a transformed cloud and the same
            generator state, the same grasps transformed (``equigrasp.eval.equivariance``
            measures this).

    Sample-only generators (the synthesiser, :class:`~equigrasp.methods.refine.Refined`) are this
    and no more.
    """

    def sample(self, cloud: torch.Tensor, n: int, *, generator: torch.Generator | None) -> Grasp: ...


@runtime_checkable
class GraspGenerator(GraspSampler, Protocol):
    """A grasp method: a :class:`GraspSampler` that is trained and saved as safetensors + JSON config.

    Members (besides ``sample``):
        loss(batch) -> (loss, logs): the training loss of one batch (a scalar tensor with a
            graph) and named float terms to log (``{"loss/contact": 0.12, ...}``). ``batch`` is
            whatever the method's data loader yields (a mapping of tensors).
        save_pretrained(directory): write weights (safetensors) and the constructor arguments
            (JSON) into ``directory``.
        from_pretrained(directory) (classmethod): rebuild exactly what ``save_pretrained`` wrote.
    """

    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]: ...

    def save_pretrained(self, directory: str | os.PathLike) -> Path: ...

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> GraspGenerator: ...


def draw_indices(total: int, n: int, generator: torch.Generator | None) -> torch.Tensor:
    """(n,) indices into ``range(total)``: without replacement when ``n <= total``, else every
    index ``n // total`` times plus a random distinct remainder, shuffled (no index is favoured)."""
    require_int(n, "n", 0)
    require(total >= 1, "cannot draw grasps from an empty set")
    repeats, rest = divmod(n, total)
    parts = [torch.arange(total)] * repeats + [torch.randperm(total, generator=generator)[:rest]]
    index = torch.cat(parts)
    return index[torch.randperm(n, generator=generator)]


class OracleGenerator:
    """The oracle row: returns grasps drawn from a given set (e.g. a dataset's grasps of an object).

    It ignores the cloud: it is only meaningful on the object its grasps belong to, in that
    object's frame. It has nothing to learn (:meth:`loss` is 0).

    Args:
        grasps: the set to draw from (all of one object).
    """

    def __init__(self, grasps: Grasp):
        require(isinstance(grasps, Grasp) and len(grasps) >= 1,
                "OracleGenerator needs a non-empty Grasp set")
        self.grasps = grasps

    def loss(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """Zero (nothing to train); ``batch`` is ignored."""
        return torch.zeros(()), {}

    def sample(self, cloud: torch.Tensor | None, n: int, *, generator: torch.Generator | None) -> Grasp:
        """``n`` grasps of the set, drawn with :func:`draw_indices` (all distinct when ``n`` does
        not exceed the set's size). ``cloud`` is checked when given, then ignored."""
        if cloud is not None:
            check_cloud(cloud, "OracleGenerator.sample")
        return self.grasps[draw_indices(len(self.grasps), n, generator)]

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``grasps.h5`` and ``config.json`` into ``directory``."""
        directory = Path(directory)
        self.grasps.save(directory / "grasps.h5")
        with atomic_write(directory / CONFIG_FILE, "w") as f:
            json.dump({"method": "oracle", "grasps": "grasps.h5"}, f, indent=2)
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> OracleGenerator:
        """Read what :meth:`save_pretrained` wrote: ``config.json`` is ``{"method": "oracle",
        "grasps": FILE}``. A model folder is self-contained: ``FILE`` is a relative path to a grasp
        file inside the folder (absolute paths and ``..`` are refused), read with
        :meth:`Grasp.load`, which validates it as every grasp file is (so the oracle never
        returns grasps equigrasp would refuse to read)."""
        directory = Path(directory)
        path = directory / CONFIG_FILE
        if not path.is_file():
            raise InvalidInputError(f"{directory} has no {CONFIG_FILE}; "
                                    "save the generator with save_pretrained first")
        try:
            config = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"{path} is not a valid model config ({exc})") from None
        require(isinstance(config, dict) and config.get("method") == "oracle",
                f"{path} is not the config of an oracle model ({{\"method\": \"oracle\", \"grasps\": FILE}})")
        unknown = sorted(set(config) - {"method", "grasps"})
        require(not unknown, f"{path}: unknown keys {unknown}; an oracle config has only 'method' and 'grasps'")
        name = config.get("grasps")
        require(isinstance(name, str) and name.strip() != "",
                f"{path}: 'grasps' must name the grasp file in the model folder (like \"grasps.h5\"), got {name!r}")
        require(not Path(name).is_absolute() and ".." not in Path(name).parts,
                f"{path}: 'grasps' must be a path inside the model folder, got {name!r}; copy the grasp file "
                f"into {directory} and name it relative to the folder")
        grasps = directory / name
        require(grasps.is_file(), f"{path}: 'grasps' names {name!r}, which is not a file in {directory}")
        return cls(Grasp.load(grasps))
