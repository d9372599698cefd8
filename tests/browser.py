"""Headless Chromium for page tests (Debian's ``chromium`` package; .ci/run installs it).

A test that needs it calls :func:`chromium_or_skip`: locally it skips with the install line when
the browser is absent; with ``EQUIGRASP_REQUIRE_BROWSER=1`` (set by .ci/run) it fails instead,
so CI can never pass by skipping the browser tests.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--disable-dev-shm-usage", "--no-first-run", "--virtual-time-budget=6000")


def chromium_or_skip() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path:
        return path
    message = "headless Chromium is not installed (apt-get install chromium)"
    if os.environ.get("EQUIGRASP_REQUIRE_BROWSER") == "1":
        pytest.fail(message)
    pytest.skip(message)


def _run(browser: str, *args: str, cwd: Path, timeout: float = 120) -> str:
    done = subprocess.run([browser, *FLAGS, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "HOME": str(cwd)})
    assert done.returncode == 0, f"chromium failed ({done.returncode}): {done.stderr[-2000:]}"
    return done.stdout


def load_page(url: str, tmp_path: Path, size: tuple[int, int] = (1000, 700)) -> tuple[str, str, bytes]:
    """(status, errors, png): the body's ``data-status`` and ``#errors`` text after the page's
    scripts ran, and a screenshot."""
    browser = chromium_or_skip()
    dom = _run(browser, "--dump-dom", url, cwd=tmp_path)
    status = re.search(r'<body[^>]*data-status="([^"]*)"', dom)
    errors = re.search(r'<div id="errors">(.*?)</div>', dom, re.S)
    shot = tmp_path / "screenshot.png"
    _run(browser, f"--window-size={size[0]},{size[1]}", f"--screenshot={shot}", url, cwd=tmp_path)
    return (status.group(1) if status else "missing", errors.group(1).strip() if errors else "",
            shot.read_bytes())
