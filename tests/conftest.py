"""Skip tests parametrised over a hand whose asset package (an extra) is not installed."""

from __future__ import annotations

import pytest
from extras import missing_hand_reason


def pytest_collection_modifyitems(config, items):
    for item in items:
        callspec = getattr(item, "callspec", None)
        name = callspec.params.get("name") if callspec is not None else None
        reason = missing_hand_reason(name) if isinstance(name, str) else None
        if reason:
            item.add_marker(pytest.mark.skip(reason=reason))
