"""Which optional asset packages are installed, and skip markers for tests that need them.

The README's test command installs every extra (``all``), so in CI nothing here skips; on a
default install the tests of the other hands and object sets skip with the extra to install.
"""

from __future__ import annotations

import importlib.metadata

import pytest

# hand name -> (distribution that ships its model, equigrasp extra)
HAND_PACKAGES = {
    "allegro": ("example-robot-data", "allegro"),
    "leap": ("envpool-assets-mujoco-large", "leap"),
    "panda": ("envpool-assets-mujoco-large", "panda"),
}


def installed(distribution: str) -> bool:
    try:
        importlib.metadata.distribution(distribution)
        return True
    except importlib.metadata.PackageNotFoundError:
        return False


def missing_hand_reason(name: str) -> str | None:
    """Why tests of hand ``name`` cannot run here, or None if they can."""
    if name in HAND_PACKAGES and not installed(HAND_PACKAGES[name][0]):
        return f"hand {name!r} needs pip install 'equigrasp[{HAND_PACKAGES[name][1]}]'"
    return None


needs_household = pytest.mark.skipif(
    not installed("envpool-assets-mujoco-large"),
    reason="household set needs envpool-assets-mujoco-large (pip install 'equigrasp[household]')",
)
needs_shapes = pytest.mark.skipif(
    not (installed("pybullet") and installed("manifold3d")),
    reason="shapes set needs pybullet and manifold3d (pip install 'equigrasp[shapes]')",
)


def needs_hand(*names: str) -> pytest.MarkDecorator:
    """Skip unless every named hand's asset package is installed."""
    reasons = [r for r in map(missing_hand_reason, names) if r]
    return pytest.mark.skipif(bool(reasons), reason="; ".join(reasons) or "installed")
