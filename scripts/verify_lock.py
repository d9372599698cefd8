"""Fail unless every package installed in this environment is pinned in the lock, at that version.

Run by scripts/setup.sh after installing: ``python scripts/verify_lock.py requirements/lock.txt``.
A package the lock does not name (a dependency added without re-locking) or one at another
version (an install that ignored the lock) is an error that says what to do. A local version
label is ignored (the lock's torch==2.13.0 is the CPU build 2.13.0+cpu here).
"""

from __future__ import annotations

import importlib.metadata
import re
import sys

SELF = {"equigrasp"}


def _name(text: str) -> str:
    return re.sub(r"[-_.]+", "-", text).lower()


def pins(path: str) -> dict[str, str]:
    out = {}
    for line in open(path, encoding="utf-8"):
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            out[_name(name)] = version.strip()
    return out


def main(path: str) -> int:
    locked = pins(path)
    problems = []
    for dist in importlib.metadata.distributions():
        name, version = _name(dist.metadata["Name"]), dist.version.split("+", 1)[0]
        if name in SELF:
            continue
        if name not in locked:
            problems.append(f"{name} {version} is installed but not in {path}")
        elif locked[name] != version:
            problems.append(f"{name} {version} is installed, {path} pins {locked[name]}")
    if problems:
        print("the environment does not match the lock:\n  " + "\n  ".join(sorted(problems))
              + "\nre-lock with `bash scripts/lock.sh` if a dependency changed, then rerun scripts/setup.sh",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "requirements/lock.txt"))
