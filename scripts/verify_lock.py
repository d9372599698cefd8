"""Fail unless every package installed in this environment is pinned in the lock, at that version.

Run by scripts/setup.sh after installing: ``python scripts/verify_lock.py requirements/lock.txt``.
A package the lock does not name (a dependency added without re-locking) or one at another
version (an install that ignored the lock) is an error that says what to do. A local version
label is ignored (the lock's torch==2.13.0 is the CPU build 2.13.0+cpu here).

``--report`` (scripts/check_latest.sh) only lists where this environment differs from the lock
(pip, setuptools and wheel left out) and exits 0.
"""

from __future__ import annotations

import importlib.metadata
import re
import sys

SELF = {"equigrasp"}
INSTALLERS = {"pip", "setuptools", "wheel"}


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


def differences(path: str, skip: set[str]) -> tuple[list[tuple[str, str, str | None]], int]:
    """(name, installed version, locked version or None) of every installed package that differs
    from the lock, sorted, and how many match it; ``skip`` names are left out."""
    locked, differ, same = pins(path), [], 0
    for dist in importlib.metadata.distributions():
        name, version = _name(dist.metadata["Name"]), dist.version.split("+", 1)[0]
        if name in skip:
            continue
        if locked.get(name) == version:
            same += 1
        else:
            differ.append((name, version, locked.get(name)))
    return sorted(differ), same


def main(argv: list[str]) -> int:
    report = "--report" in argv
    args = [a for a in argv if a != "--report"]
    path = args[0] if args else "requirements/lock.txt"
    differ, same = differences(path, SELF | INSTALLERS if report else SELF)
    if report:
        for name, version, pinned in differ:
            print(f"  {name}: {pinned or 'not in the lock'} -> {version}")
        print(f"  ({same} packages as locked)")
        return 0
    if differ:
        problems = [f"{name} {version} is installed but not in {path}" if pinned is None
                    else f"{name} {version} is installed, {path} pins {pinned}" for name, version, pinned in differ]
        print("the environment does not match the lock:\n  " + "\n  ".join(problems)
              + "\nre-lock with `bash scripts/lock.sh` if a dependency changed, then rerun scripts/setup.sh",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
