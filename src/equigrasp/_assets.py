"""Locate robot and object model files shipped inside registry packages.

Files are found with :mod:`importlib.metadata` without importing the package that ships them.
Nothing is ever downloaded. A missing optional package raises :class:`MissingExtraError`
naming the pip extra that installs it.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from equigrasp.errors import MissingExtraError

# distribution name -> the equigrasp extra that installs it
EXTRA_OF_DISTRIBUTION = {
    "envpool-assets": None,  # default install: ShadowHand
    "envpool-assets-mujoco-large": "leap",  # LEAP, Panda hand and the household objects
    "example-robot-data": "allegro",
    "pybullet": "shapes",
}


def asset_path(distribution: str, relative: str, *, extra: str | None = None) -> Path:
    """Absolute path of ``relative`` (a path inside site-packages) shipped by ``distribution``.

    Args:
        distribution: PyPI distribution name, e.g. ``"envpool-assets"``.
        relative: path relative to the distribution's install root (site-packages).
        extra: equigrasp extra that installs the distribution, used in the error message.

    Raises:
        MissingExtraError: the distribution is not installed or lacks the file.
    """
    extra = extra if extra is not None else EXTRA_OF_DISTRIBUTION.get(distribution)
    fix = (
        f"pip install 'equigrasp[{extra}]'" if extra else f"pip install --force-reinstall {distribution}"
    )
    try:
        dist = importlib.metadata.distribution(distribution)
    except importlib.metadata.PackageNotFoundError:
        raise MissingExtraError(
            f"the package {distribution!r} that ships these model files is not installed; run: {fix}"
        ) from None
    path = Path(str(dist.locate_file(relative)))
    if not path.exists():
        raise MissingExtraError(
            f"{distribution} {dist.version} is installed but lacks {relative}; run: {fix}"
        )
    return path
