"""`Grasp`: a batch of hand poses on one object, and its HDF5 file format.

A grasp is the pose of the hand model's root body in the object frame, ``T_object_root =
[rotation | translation]``, plus the hand's joint angles in the order of the hand's
``joint_names`` (the model's own names). Units are metres and radians. The file format is
described in ``docs/grasp-format.md`` so that files can be read without equigrasp.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from equigrasp._io import atomic_path
from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.so3 import matrix_to_rot6d, orthonormality, rot6d_to_matrix

FORMAT_VERSION = 1
UNITS = "m,rad"

# Per-grasp optional fields: name -> trailing shape given K joints and C contacts.
_JOINT_FIELDS = ("joints", "pregrasp_joints", "squeeze_joints")
_CONTACT_FIELDS = ("contacts", "normals", "forces")
_OPTIONAL_FIELDS = ("pregrasp_joints", "squeeze_joints", "pregrasp_rotation", "pregrasp_translation",
                    "contacts", "normals", "forces", "scores")
_TENSOR_FIELDS = ("rotation", "translation", "joints", *_OPTIONAL_FIELDS)


@dataclasses.dataclass(frozen=True, eq=False)
class Grasp:
    """B grasps of one hand, in the object frame.

    Attributes:
        hand: registered hand name, e.g. ``"shadow"``.
        rotation: (B, 3, 3) R_object_root.
        translation: (B, 3) p_object_root in metres.
        joints: (B, K) joint angles (rad; prismatic joints in m) in ``joint_names`` order.
        joint_names: K names, the hand model's own joint names.
        pregrasp_joints, squeeze_joints: optional (B, K): where the fingers start and the
            targets they are driven to past the grasp (BODex / DexGraspBench convention).
        pregrasp_rotation, pregrasp_translation: optional (B, 3, 3) and (B, 3), given together:
            the root's pose at the pregrasp where it differs from the grasp's (BODex moves the
            wrist while the fingers close); the judge then moves the root from it to the grasp.
        contacts, normals, forces: optional (B, C, 3) contact points (object frame), unit
            object-surface normals at them, and contact forces (N).
        scores: optional (B,) a method's own score (higher is better).
        object_id: optional id of the object the grasps belong to.
    """

    hand: str
    rotation: torch.Tensor
    translation: torch.Tensor
    joints: torch.Tensor
    joint_names: tuple[str, ...]
    pregrasp_joints: torch.Tensor | None = None
    squeeze_joints: torch.Tensor | None = None
    pregrasp_rotation: torch.Tensor | None = None
    pregrasp_translation: torch.Tensor | None = None
    contacts: torch.Tensor | None = None
    normals: torch.Tensor | None = None
    forces: torch.Tensor | None = None
    scores: torch.Tensor | None = None
    object_id: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        require(isinstance(self.rotation, torch.Tensor), "Grasp.rotation must be a torch.Tensor")
        b, k = len(self.rotation), len(self.joint_names)
        expected = {"rotation": (b, 3, 3), "translation": (b, 3), "joints": (b, k),
                    "pregrasp_joints": (b, k), "squeeze_joints": (b, k), "scores": (b,),
                    "pregrasp_rotation": (b, 3, 3), "pregrasp_translation": (b, 3)}
        require((self.pregrasp_rotation is None) == (self.pregrasp_translation is None),
                "Grasp.pregrasp_rotation and Grasp.pregrasp_translation come together: give both or neither")
        contact_count = None
        for name in _CONTACT_FIELDS:
            value = getattr(self, name)
            if value is not None:
                contact_count = value.shape[1] if value.ndim == 3 else -1
                break
        for name in _CONTACT_FIELDS:
            expected[name] = (b, contact_count, 3)
        for name, shape in expected.items():
            value = getattr(self, name)
            if value is None:
                continue
            require(isinstance(value, torch.Tensor), f"Grasp.{name} must be a torch.Tensor")
            require(tuple(value.shape) == shape,
                    f"Grasp.{name} has shape {tuple(value.shape)}, expected {shape} "
                    f"(B={b} grasps, K={k} joints of hand {self.hand!r})")

    # ----------------------------------------------------------------------------- container
    def __len__(self) -> int:
        return self.rotation.shape[0]

    def _tensors(self) -> dict[str, torch.Tensor]:
        return {n: getattr(self, n) for n in _TENSOR_FIELDS if getattr(self, n) is not None}

    def __getitem__(self, index: int | slice | torch.Tensor | Sequence[int]) -> Grasp:
        """Select grasps; an int keeps the batch dimension (returns a batch of one)."""
        if isinstance(index, int):
            index = slice(index, index + 1) if index != -1 else slice(-1, None)
        elif not isinstance(index, (slice, torch.Tensor)):
            index = torch.as_tensor(index)
            if index.numel() == 0:  # an empty list selects nothing (as_tensor([]) is float)
                index = index.long()
        return dataclasses.replace(self, **{n: v[index] for n, v in self._tensors().items()})

    @staticmethod
    def cat(grasps: Sequence[Grasp]) -> Grasp:
        """Concatenate grasps of the same hand; optional fields are kept only if all have them."""
        require(len(grasps) > 0, "Grasp.cat needs at least one Grasp")
        first = grasps[0]
        for g in grasps[1:]:
            require(g.hand == first.hand and g.joint_names == first.joint_names,
                    f"cannot concatenate grasps of hands {first.hand!r} and {g.hand!r}")
        fields: dict[str, torch.Tensor | None] = {}
        for name in _TENSOR_FIELDS:
            values = [getattr(g, name) for g in grasps]
            fields[name] = torch.cat(values) if all(v is not None for v in values) else None
        ids = {g.object_id for g in grasps}
        return dataclasses.replace(first, object_id=ids.pop() if len(ids) == 1 else None, **fields)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> Grasp:
        return dataclasses.replace(
            self, **{n: v.to(device=device, dtype=dtype) for n, v in self._tensors().items()})

    # ----------------------------------------------------------------------------- transforms
    def transform(self, rotation: torch.Tensor, translation: torch.Tensor,
                  scale: float | torch.Tensor = 1.0) -> Grasp:
        """Grasps of the object after it is moved by x' = s R x + t (SE(3) when s = 1, else SIM(3)).

        The hand itself is not scaled: its root pose becomes (R R_g, s R t_g + t), joints are
        unchanged, contacts move with the object, normals and forces rotate.

        Args:
            rotation: (3, 3) R. translation: (3,) t. scale: s > 0.
        """
        rotation = torch.as_tensor(rotation, dtype=self.rotation.dtype)
        translation = torch.as_tensor(translation, dtype=self.rotation.dtype)
        scale = torch.as_tensor(scale, dtype=self.rotation.dtype)
        require(rotation.shape == (3, 3) and translation.shape == (3,),
                "transform takes rotation (3, 3) and translation (3,)")
        err, det = orthonormality(rotation)
        require(float(err) < 1e-4 and float(det) > 0,
                "transform needs a proper rotation (orthonormal, det +1); got a matrix that is not")
        require(bool(scale > 0), f"scale must be positive, got {float(scale)}")
        moved = {
            "rotation": rotation @ self.rotation,
            "translation": scale * self.translation @ rotation.T + translation,
        }
        if self.pregrasp_rotation is not None:
            moved["pregrasp_rotation"] = rotation @ self.pregrasp_rotation
            moved["pregrasp_translation"] = scale * self.pregrasp_translation @ rotation.T + translation
        if self.contacts is not None:
            moved["contacts"] = scale * self.contacts @ rotation.T + translation
        for name in ("normals", "forces"):
            if getattr(self, name) is not None:
                moved[name] = getattr(self, name) @ rotation.T
        return dataclasses.replace(self, **moved)

    # ----------------------------------------------------------------------------- vectors
    def to_vector(self) -> torch.Tensor:
        """(B, 9 + K) = [translation (3), 6D rotation (6, first two columns of R), joints (K)]."""
        return torch.cat([self.translation, matrix_to_rot6d(self.rotation), self.joints], dim=-1)

    @staticmethod
    def from_vector(hand: str, joint_names: Sequence[str], vector: torch.Tensor,
                    **optional: torch.Tensor | str | None) -> Grasp:
        """Inverse of :meth:`to_vector`; the 6D part is orthonormalised (Gram-Schmidt)."""
        k = len(joint_names)
        require(vector.ndim == 2 and vector.shape[1] == 9 + k,
                f"grasp vector must be (B, {9 + k}) for {k} joints, got {tuple(vector.shape)}")
        return Grasp(hand, rot6d_to_matrix(vector[:, 3:9]), vector[:, :3], vector[:, 9:],
                     tuple(joint_names), **optional)

    # ----------------------------------------------------------------------------- checks
    def validate(self, joint_limits: torch.Tensor | None = None, *, atol: float = 1e-4,
                 source: str = "grasp") -> None:
        """Raise InvalidInputError unless values are finite, rotations orthonormal with det +1,
        and (given (K, 2) limits) joints lie within them up to ``atol``."""
        for name, value in self._tensors().items():
            bad = ~torch.isfinite(value)
            if bad.any():
                first = int(bad.reshape(len(value), -1).any(-1).nonzero()[0, 0])
                raise InvalidInputError(f"{source}: {name} of grasp {first} is not finite")
        for name in ("rotation", "pregrasp_rotation"):
            if getattr(self, name) is None:
                continue
            err, det = orthonormality(getattr(self, name))
            bad = (err > 1e-3) | (det < 0)
            if bad.any():
                first = int(bad.nonzero()[0, 0])
                raise InvalidInputError(
                    f"{source}: {name} of grasp {first} is not a rotation matrix "
                    f"(|R^T R - I| = {float(err[first]):.2e}, det = {float(det[first]):.3f}); "
                    "store R_object_root as an orthonormal 3x3 matrix with det +1")
        if joint_limits is None:
            return
        # Only the grasp itself must respect the limits: squeeze targets may lie past them.
        q = self.joints
        lo, hi = joint_limits[:, 0].to(q), joint_limits[:, 1].to(q)
        out = (q < lo - atol) | (q > hi + atol)
        if out.any():
            i, j = (int(v) for v in out.nonzero()[0])
            raise InvalidInputError(
                f"{source}: joints[{i}] {self.joint_names[j]} = {float(q[i, j]):.4f} is outside "
                f"its limits [{float(lo[j]):.4f}, {float(hi[j]):.4f}] of hand {self.hand!r}; "
                "joints are in radians (metres for prismatic joints)")

    def checked(self, source: str = "grasp") -> Grasp:
        """These grasps with the joints in their (registered) hand's order, after :meth:`validate`
        against that hand's limits: the one check of every grasp file read (:meth:`load`) or
        written (:meth:`save`); InvalidInputError (or UnknownNameError for the hand) names ``source``."""
        from equigrasp.hands import get_hand

        model = get_hand(self.hand)
        grasp = _reorder_joints(self, tuple(model.joint_names), source)
        grasp.validate(model.joint_limits, source=source)
        return grasp

    # ----------------------------------------------------------------------------- files
    def save(self, path: str | os.PathLike, *, validate: bool = True) -> Path:
        """Write an HDF5 grasp file atomically (temporary file, then rename). With ``validate``
        (default) it first refuses what :meth:`load` refuses (the same checks: a registered hand,
        finite values, rotation matrices, joints within the hand's limits), so no file is written
        that equigrasp cannot read back; ``validate=False`` writes anything (test fixtures)."""
        import h5py

        path = Path(path)
        if validate:
            self.checked(f"refusing to write {path}")
        with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
            self.write_to(f)
        return path

    def write_to(self, f, *, compress: bool = False) -> None:
        """Write the grasp attributes and datasets into the root of an open, writable h5py.File
        (for files that hold more than the grasps, e.g. dataset shards); ``compress`` stores the
        datasets with HDF5's shuffle + gzip filters (any HDF5 reader decodes them)."""
        import h5py

        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["hand"] = self.hand
        f.attrs["joint_names"] = np.array(self.joint_names, dtype=h5py.string_dtype())
        f.attrs["units"] = UNITS
        if self.object_id is not None:
            f.attrs["object_id"] = self.object_id
        for name, value in self._tensors().items():
            write_float32(f, name, value.detach().cpu().numpy(), compress=compress)

    @staticmethod
    def load(path: str | os.PathLike, *, validate: bool = True) -> Grasp:
        """Read an HDF5 grasp file written by :meth:`save` (or by anyone following
        docs/grasp-format.md). Joints stored in another order of the same names are reordered to
        the hand's order. With ``validate`` (default) values must be finite, rotations
        orthonormal and joints within the hand's limits; ``validate=False`` only checks shapes."""
        return _load(Path(path), validate)


def write_float32(group, name: str, data, *, compress: bool = False) -> None:
    """``group[name] = data`` as float32 (an h5py group); ``compress``: HDF5's shuffle + gzip
    filters (left off for empty arrays, which HDF5 cannot chunk)."""
    data = np.asarray(data, dtype=np.float32)
    filters = {"compression": "gzip", "shuffle": True} if compress and data.size else {}
    group.create_dataset(name, data=data, **filters)


def _load(path: Path, validate: bool) -> Grasp:
    import h5py

    if not path.is_file():
        raise InvalidInputError(f"grasp file {path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InvalidInputError(f"{path} is not a readable HDF5 grasp file ({exc})") from None
    with f:
        attrs = dict(f.attrs)
        for key in ("format_version", "hand", "joint_names", "units"):
            require(key in attrs, f"{path}: missing attribute {key!r}; see docs/grasp-format.md")
        version = attrs["format_version"]
        require(np.ndim(version) == 0 and np.issubdtype(np.asarray(version).dtype, np.integer)
                and int(version) >= 1,
                f"{path}: format_version must be a positive integer, got {version!r}")
        version = int(version)
        require(version <= FORMAT_VERSION,
                f"{path}: format_version {version} is newer than this equigrasp reads "
                f"({FORMAT_VERSION}); upgrade equigrasp")
        require(_text(attrs["units"]) == UNITS,
                f"{path}: units are {_text(attrs['units'])!r}, equigrasp files use {UNITS!r} "
                "(metres, radians); convert before saving")
        for key in ("rotation", "translation", "joints"):
            require(key in f, f"{path}: missing dataset {key!r}; see docs/grasp-format.md")
        data = {}
        for name in _TENSOR_FIELDS:
            if name in f:
                value = f[name]
                require(isinstance(value, h5py.Dataset) and value.dtype.kind == "f",
                        f"{path}: {name!r} must be a floating-point dataset")
                data[name] = torch.from_numpy(np.asarray(value, dtype=np.float32))
        hand = _text(attrs["hand"])
        names = tuple(_text(n) for n in np.atleast_1d(attrs["joint_names"]))
        object_id = _text(attrs["object_id"]) if "object_id" in attrs else None
    source = str(path)
    try:
        grasp = Grasp(hand=hand, joint_names=names, object_id=object_id, **data)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{source}: {exc}") from None
    return grasp.checked(source) if validate else grasp


def _reorder_joints(grasp: Grasp, target: tuple[str, ...], source: str) -> Grasp:
    if grasp.joint_names == target:
        return grasp
    if sorted(grasp.joint_names) != sorted(target):
        missing = sorted(set(target) - set(grasp.joint_names))
        extra = sorted(set(grasp.joint_names) - set(target))
        raise InvalidInputError(
            f"{source}: joint_names do not match hand {grasp.hand!r} "
            f"(missing {missing}, unknown {extra}); see `equigrasp hands` for the names")
    order = torch.tensor([grasp.joint_names.index(n) for n in target])
    fields = {n: getattr(grasp, n)[:, order] for n in _JOINT_FIELDS if getattr(grasp, n) is not None}
    return dataclasses.replace(grasp, joint_names=target, **fields)


def _text(value: object) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
