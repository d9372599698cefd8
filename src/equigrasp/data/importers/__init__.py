"""Importers for public grasp-dataset formats; each maps the source's hand frame and joint
order onto equigrasp's (docs/data.md, "Importers").

>>> grasps = import_grasps("dexgraspnet", "data/dataset/")   # {object key: Grasp}
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

from equigrasp._io import atomic_write
from equigrasp.data.importers.acronym import import_acronym
from equigrasp.data.importers.dexgraspanything import import_dexgraspanything
from equigrasp.data.importers.dexgraspnet import import_dexgraspnet
from equigrasp.data.importers.multidex import import_multidex
from equigrasp.data.shards import shard_stem as shard_name
from equigrasp.errors import UnknownNameError
from equigrasp.grasp import Grasp

Importer = Callable[..., dict[str, Grasp]]

# format name -> importer(path, *, out_of_range="clip") -> {object name: Grasp}
IMPORT_FORMATS: dict[str, Importer] = {
    "dexgraspnet": import_dexgraspnet,
    "multidex": import_multidex,  # also GenDexGrasp and Scene-Diffuser's shadowhand.pt
    "dexgraspanything": import_dexgraspanything,
    "acronym": import_acronym,
}


def import_grasps(format: str, path: str | os.PathLike, **kw) -> dict[str, Grasp]:
    """Read ``path`` (a file or a folder of files) in ``format`` -> {object name: Grasp}.

    Keyword arguments go to the importer (``out_of_range``: ``clip`` | ``drop`` | ``error``)."""
    if format not in IMPORT_FORMATS:
        raise UnknownNameError(f"unknown grasp format {format!r}; formats: {', '.join(IMPORT_FORMATS)}")
    return IMPORT_FORMATS[format](path, **kw)


def run_import_command(format: str, path: str | os.PathLike, out_dir: str | os.PathLike,
                       **kw) -> int:
    """``equigrasp import FORMAT PATH --out DIR``: one grasp file ``<object>.h5`` per object
    (written atomically with :meth:`Grasp.save`) plus ``index.json``; prints a summary, returns 0.
    Every object's grasps pass :meth:`Grasp.checked` (what reading them back checks) before any
    file is written."""
    grasps = import_grasps(format, path, **kw)
    for name, grasp in grasps.items():
        grasp.checked(f"{path}: object {name!r}")
    out = Path(out_dir)
    index = {"format": format, "source": str(path), "objects": {}}
    used: set[str] = set()
    for name, grasp in grasps.items():
        stem = shard_name(name)
        while stem in used:  # two keys that sanitise alike
            stem += "_"
        used.add(stem)
        grasp.save(out / f"{stem}.h5")
        entry = {"file": f"{stem}.h5", "hand": grasp.hand, "grasps": len(grasp)}
        if grasp.scores is not None:
            entry["positives"] = int((grasp.scores > 0.5).sum())
        index["objects"][name] = entry
    with atomic_write(out / "index.json", "w") as f:
        json.dump(index, f, indent=2)
    total = sum(len(g) for g in grasps.values())
    print(f"imported {total} grasps on {len(grasps)} objects from {path} ({format}) into {out}")
    return 0


__all__ = ["IMPORT_FORMATS", "import_grasps", "run_import_command", "shard_name"]
