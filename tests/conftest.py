"""Skip tests parametrised over a hand whose asset package (an extra) is not installed; the
``one_thread`` fixture (``pytestmark = pytest.mark.usefixtures("one_thread")``)."""

from __future__ import annotations

import pytest
import torch
from extras import missing_hand_reason


@pytest.fixture
def one_thread():
    """One torch thread for the test: tiny ops on a busy 2-core machine run many times faster."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def pytest_collection_modifyitems(config, items):
    for item in items:
        callspec = getattr(item, "callspec", None)
        name = callspec.params.get("name") if callspec is not None else None
        reason = missing_hand_reason(name) if isinstance(name, str) else None
        if reason:
            item.add_marker(pytest.mark.skip(reason=reason))
