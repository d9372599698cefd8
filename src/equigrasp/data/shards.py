"""A grasp dataset on disk: one shard per object and an index.

Layout of a dataset folder::

    DIR/index.json          what the dataset holds (written atomically, rebuilt from the shards)
    DIR/shards/<stem>.h5    one object's grasps, passing and failing, with labels and metrics

A shard is a grasp file (``docs/grasp-format.md``; :meth:`Grasp.load` reads it and ignores the
rest) with two more groups:

* ``labels/success`` (B,) uint8, 1 where the grasp passed the judge; ``labels/reason`` (B,)
  UTF-8 strings, the judge's reason (``passed``, ``penetration``, ``push``, ...).
* ``metrics/<name>`` (B,) or (B, 6) float32: per-grasp figures (energy terms, penetration, Q1,
  per-direction shake displacement ...). Names are free; :data:`SHAKE_METRICS` are per direction.

and root attributes ``object_id`` (always) and ``attrs_json`` (a JSON object: how the shard was
made). Datasets are stored with HDF5's shuffle + gzip filters. A shard is written atomically, so
one that exists is complete: a run that is killed and restarted skips the shards it finds
(:func:`finished_objects`).

Verdicts of further judges are metrics ``judge_<preset>`` (B,) float32 0/1 (:data:`JUDGE_PREFIX`):
the panda pipeline stores the shared shake test's that way beside its lift-test labels, and
``equigrasp synth`` every other shake-test preset's beside the first (``--also-judge``; by
default a new folder gets them all), with the penetration that preset's simulator measured at
the grasp pose, ``sim_penetration_<preset>`` (B,) m (:data:`SIM_PENETRATION_PREFIX`).
``attrs["judge_presets"]`` maps each preset whose verdicts the shard holds to its identity
(:func:`equigrasp.sim.preset_record`), so labels made by an earlier version of a preset are
found (:func:`equigrasp.sim.stale_fields`) and remade by ``equigrasp relabel``
(:mod:`equigrasp.data.labels`).

A shard may hold only some of the failing candidates (:func:`thin_failed`: every candidate that
passes the judge or any ``judge_*`` verdict, and the first ``keep_failed`` of those that fail
them all, in synthesis order). Its ``attrs`` then keep the counts of everything judged:
``candidates`` (how many), ``reasons`` (reason -> how many), ``judge_passed`` (preset -> how many
passed that ``judge_*`` verdict) and ``keep_failed``; :attr:`Shard.candidates`,
:meth:`Shard.reason_counts` and :meth:`Shard.judge_counts` read them (a shard without them holds
every candidate). A verdict added to a thinned shard later (``equigrasp relabel``) is known only
for the kept rows: its count over every candidate is then an estimate,
``attrs["judge_passed_estimate"]`` (preset -> number), made from ``attrs["failed_sample_rows"]``
(the kept rows that had failed every judge when the shard was thinned, a uniform sample of
those; :meth:`Shard.judge_estimates`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from equigrasp._io import atomic_path, atomic_write, read_document
from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.grasp import Grasp, write_float32

INDEX_FORMAT = "equigrasp-dataset"
INDEX_VERSION = 1
SHAKE_METRICS = ("shake_displacement", "shake_rotation", "shake_passed")
JUDGE_PREFIX = "judge_"  # metric judge_<preset>: (B,) 0/1 verdict of that shake-test preset
SIM_PENETRATION_PREFIX = "sim_penetration_"  # metric sim_penetration_<preset>: (B,) m, that preset's simulator


@dataclass(frozen=True)
class Shard:
    """One object's grasps with their judge labels.

    Attributes:
        grasp: B grasps (object frame), ``grasp.object_id`` set.
        success: (B,) bool, passed the judge. reason: B strings.
        metrics: name -> (B,) or (B, 6) float32 array.
        attrs: how it was made (JSON-ready dict).
    """

    grasp: Grasp
    success: np.ndarray
    reason: tuple[str, ...]
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        b = len(self.grasp)
        require(self.grasp.object_id is not None, "Shard.grasp needs an object_id")
        require(np.shape(self.success) == (b,), f"Shard.success must be ({b},), got {np.shape(self.success)}")
        require(len(self.reason) == b, f"Shard.reason must hold {b} strings, got {len(self.reason)}")
        for name, value in self.metrics.items():
            require(np.shape(value)[:1] == (b,), f"Shard metric {name!r} must have {b} rows, got {np.shape(value)}")

    @property
    def object_id(self) -> str:
        return self.grasp.object_id

    def passed(self) -> Grasp:
        """The grasps that passed the judge."""
        return self.grasp[np.flatnonzero(self.success).tolist()]

    @property
    def candidates(self) -> int:
        """How many candidates were judged (more than ``len(grasp)`` when failing ones were dropped)."""
        return int(self.attrs.get("candidates", len(self.grasp)))

    def reason_counts(self) -> dict[str, int]:
        """Judge reason -> number of candidates, over every candidate judged (sorted by reason)."""
        counts = self.attrs.get("reasons")
        if counts is None:
            counts = {r: self.reason.count(r) for r in set(self.reason)}
        return {r: int(counts[r]) for r in sorted(counts)}

    def judge_verdicts(self) -> dict[str, np.ndarray]:
        """Preset -> (B,) bool verdicts of the kept grasps, from the ``judge_<preset>`` metrics."""
        return {name[len(JUDGE_PREFIX):]: np.asarray(value) > 0.5 for name, value in sorted(self.metrics.items())
                if name.startswith(JUDGE_PREFIX)}

    def judge_counts(self) -> dict[str, int] | None:
        """Preset -> number of candidates that passed its ``judge_*`` verdict, over every candidate
        judged; None for a shard thinned before these counts were recorded (its kept rows no
        longer tell)."""
        counts = self.attrs.get("judge_passed")
        if counts is None:
            if "keep_failed" in self.attrs and self.judge_verdicts():
                return None
            counts = {preset: int(v.sum()) for preset, v in self.judge_verdicts().items()}
        return {preset: int(counts[preset]) for preset in sorted(counts)}

    def judge_estimates(self) -> dict[str, float | None]:
        """Preset -> number of candidates that passed its ``judge_*`` verdict over every candidate
        judged: exact where known (:meth:`judge_counts`), else ``attrs["judge_passed_estimate"]``
        (a verdict added after thinning), else None."""
        exact = self.judge_counts() or {}
        estimates = self.attrs.get("judge_passed_estimate") or {}
        return {preset: exact.get(preset, estimates.get(preset)) for preset in self.judge_verdicts()}

    def passes_any(self) -> np.ndarray:
        """(B,) bool: passed the judge (``success``) or any ``judge_*`` verdict."""
        passing = np.asarray(self.success, dtype=bool).copy()
        for verdict in self.judge_verdicts().values():
            passing |= verdict
        return passing


def thin_failed(shard: Shard, keep_failed: int) -> Shard:
    """``shard`` with every passing grasp and only its first ``keep_failed`` failing ones.

    A grasp passes if it passed the judge or any stored ``judge_*`` verdict
    (:meth:`Shard.passes_any`), so a dataset labelled by several judges keeps every positive of
    each. Rows keep their order. Candidates of a synthesis run are drawn independently, so the
    first failing ones are an unbiased sample of all failing ones, and thinning is consistent:
    thinning a thinned shard, or one topped up with later rounds, keeps the same rows as thinning
    the whole run once. ``attrs`` gain ``candidates``, ``reasons``, ``judge_passed`` (the counts
    before thinning; ``judge_passed`` only where the shard has ``judge_*`` verdicts) and
    ``keep_failed``: the smaller of ``keep_failed`` and the one the shard already had (what an
    earlier thinning dropped stays dropped)."""
    keep_failed = min(require_int(keep_failed, "keep_failed", 0), int(shard.attrs.get("keep_failed", keep_failed)))
    passing = shard.passes_any()
    keep = np.sort(np.concatenate([np.flatnonzero(passing), np.flatnonzero(~passing)[:keep_failed]]))
    attrs = shard.attrs | {"candidates": shard.candidates, "reasons": shard.reason_counts(),
                           "keep_failed": keep_failed}
    counts = shard.judge_counts()
    if counts:
        attrs["judge_passed"] = counts
    if len(keep) < len(shard.grasp):  # its row numbers no longer hold (estimates made with it stay valid)
        attrs.pop("failed_sample_rows", None)
    return Shard(shard.grasp[keep.tolist()], shard.success[keep], tuple(shard.reason[i] for i in keep),
                 {name: value[keep] for name, value in shard.metrics.items()}, attrs)


def shard_stem(object_id: str) -> str:
    """File stem of an object id: characters outside [A-Za-z0-9._-] become '_' (``household/mug`` ->
    ``household_mug``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", object_id).lstrip(".") or "object"


def shard_path(root: str | os.PathLike, object_id: str) -> Path:
    """``root/shards/<stem>.h5`` for ``object_id``."""
    return Path(root) / "shards" / f"{shard_stem(object_id)}.h5"


def write_shard(path: str | os.PathLike, shard: Shard) -> Path:
    """Write ``shard`` atomically to ``path``."""
    import h5py

    path = Path(path)
    # HDF5 1.10's file format: its single-chunk index and compact headers halve a small shard's size
    with atomic_path(path) as tmp, h5py.File(tmp, "w", libver=("v110", "latest")) as f:
        shard.grasp.write_to(f, compress=True)
        f.attrs["attrs_json"] = json.dumps(shard.attrs, sort_keys=True)
        labels = f.create_group("labels")
        labels.create_dataset("success", data=np.asarray(shard.success, dtype=np.uint8))
        if shard.reason:  # fixed-length UTF-8 bytes, compressed (variable-length strings are not)
            labels.create_dataset("reason", data=np.array([r.encode() for r in shard.reason], dtype="S"),
                                  compression="gzip", shuffle=True)
        else:
            labels.create_dataset("reason", data=np.zeros(0, "S1"))
        metrics = f.create_group("metrics")
        for name, value in shard.metrics.items():
            write_float32(metrics, name, value, compress=True)
    return path


def read_shard(path: str | os.PathLike, *, validate: bool = True) -> Shard:
    """Read a shard written by :func:`write_shard` (the grasps through :meth:`Grasp.load`)."""
    import h5py

    path = Path(path)
    grasp = Grasp.load(path, validate=validate)
    with h5py.File(path, "r") as f:
        require("labels" in f and "success" in f["labels"] and "reason" in f["labels"],
                f"{path} is a grasp file but not a dataset shard (no labels/success, labels/reason); "
                "write shards with equigrasp.data.shards.write_shard")
        success = np.asarray(f["labels/success"]).astype(bool)
        reason = tuple(r.decode() if isinstance(r, bytes) else str(r) for r in f["labels/reason"][()])
        metrics = {n: np.asarray(v, dtype=np.float32) for n, v in f["metrics"].items()} if "metrics" in f else {}
        try:
            attrs = json.loads(f.attrs.get("attrs_json", "{}"))
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{path}: attrs_json is not valid JSON ({exc})") from None
    try:
        return Shard(grasp, success, reason, metrics, attrs)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{path}: {exc}") from None


def finished_objects(root: str | os.PathLike) -> dict[str, Path]:
    """{object_id: shard path} of the shards under ``root/shards`` (only complete files exist)."""
    import h5py

    out = {}
    for path in sorted((Path(root) / "shards").glob("*.h5")):
        if not h5py.is_hdf5(path):
            continue  # not an HDF5 file: never a shard of ours (those are renamed into place whole)
        with h5py.File(path, "r") as f:  # other errors (locking, permissions) must not hide a shard
            object_id = f.attrs.get("object_id")
        if object_id is not None:
            out[object_id.decode() if isinstance(object_id, bytes) else str(object_id)] = path
    return out


def shard_summary(shard: Shard) -> dict:
    """The index entry of a shard: counts and mean figures (JSON-ready)."""
    entry = {"grasps": len(shard.grasp), "candidates": shard.candidates, "passed": int(shard.success.sum()),
             "hand": shard.grasp.hand}
    counts = shard.judge_counts()
    if counts:
        entry["judge_passed"] = counts
    for name in ("penetration", "q1"):
        if name in shard.metrics and shard.success.any():
            entry[f"{name}_passed_mean"] = float(np.mean(shard.metrics[name][shard.success]))
    if "seconds" in shard.attrs:
        entry["seconds"] = shard.attrs["seconds"]
    return entry


def write_index(root: str | os.PathLike, info: dict | None = None) -> dict:
    """Rebuild ``root/index.json`` from the shards found under ``root/shards``; returns it.

    ``info`` (JSON-ready) is stored under ``"info"`` (e.g. the command and config that built it);
    without it the old index's info is kept."""
    root = Path(root)
    old = load_index(root) if (root / "index.json").exists() else {}
    objects = {}
    for object_id, path in finished_objects(root).items():
        entry = shard_summary(read_shard(path, validate=False))
        objects[object_id] = {"file": str(path.relative_to(root))} | entry
    index = {"format": INDEX_FORMAT, "version": INDEX_VERSION,
             "info": info if info is not None else old.get("info", {}), "objects": objects}
    with atomic_write(root / "index.json", "w") as f:
        json.dump(index, f, indent=1, sort_keys=True)
    return index


@contextlib.contextmanager
def dataset_lock(root: str | os.PathLike, command: str = "synth"):
    """Hold the dataset folder ``root``'s lock (``root/.synth.lock``) for a command that writes its
    shards (``synth``, ``relabel``); a clear error while another one holds it."""
    import fcntl

    root = Path(root)
    with open(root / ".synth.lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InvalidInputError(f"another `equigrasp synth` or `equigrasp relabel` is writing into {root}; "
                                    f"wait for it" + (" or choose a new --out" if command == "synth" else "")) from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def remove_stale_temporaries(root: str | os.PathLike) -> int:
    """Delete the temporary files a killed shard writer left in ``root/shards`` (call it holding
    :func:`dataset_lock`, which rules out a live writer); returns how many."""
    stale = list((Path(root) / "shards").glob(".*.tmp"))
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


def load_index(root: str | os.PathLike) -> dict:
    """Read ``root/index.json`` (clear errors for a missing or foreign file)."""
    return read_document(Path(root) / "index.json", INDEX_FORMAT, INDEX_VERSION, kind="dataset index",
                         missing=f"{root} is not an equigrasp dataset folder "
                                 "(build one with `equigrasp synth` or `equigrasp import`)")
