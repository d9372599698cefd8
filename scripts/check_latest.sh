#!/usr/bin/env bash
# Does equigrasp work with the newest releases its ranges admit? Run before every release and
# before changing the lock (docs/install.md).
#   bash scripts/check_latest.sh [PYTEST ARGS...]     e.g.  bash scripts/check_latest.sh -x -q
# Builds a fresh venv in a temporary folder, with no pip cache, installs torch==2.13.0 and then
# equigrasp[all,test] from pyproject.toml's ranges alone (no lock), runs the suite there, and
# prints what it resolved against requirements/lock.txt and which newer releases the ranges
# keep out. CI keeps using the lock, so a new upstream release cannot block a submission; this
# is how the project finds out about one. Exit code: the suite's.
set -uo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
work="$(mktemp -d -t equigrasp-latest.XXXXXX)"
trap 'rm -rf "$work"' EXIT
export PIP_NO_CACHE_DIR=1
python3 -m venv "$work/venv"
pip=("$work/venv/bin/python" -m pip install -q)
"${pip[@]}" --upgrade pip && "${pip[@]}" torch==2.13.0 && "${pip[@]}" -e "$root[all,test]" \
    || { echo "check_latest: the install from the ranges failed"; exit 1; }
echo "== resolved from the ranges, where it differs from the lock"
"$work/venv/bin/python" - "$root/requirements/lock.txt" <<'PY'
import importlib.metadata, re, sys
name = lambda s: re.sub(r"[-_.]+", "-", s).lower()
lock = {}
for line in open(sys.argv[1]):
    line = line.split("#", 1)[0].strip()
    if line:
        n, _, v = line.partition("==")
        lock[name(n)] = v
same = 0
for d in sorted(importlib.metadata.distributions(), key=lambda d: name(d.metadata["Name"])):
    n, v = name(d.metadata["Name"]), d.version.split("+")[0]
    if n in ("equigrasp", "pip", "setuptools", "wheel"):
        continue
    if lock.get(n) == v:
        same += 1
    else:
        print(f"  {n}: {lock.get(n, 'not in the lock')} -> {v}")
print(f"  ({same} packages as locked)")
PY
echo "== newer releases that the ranges (ours or our dependencies') keep out"
"$work/venv/bin/python" -m pip list --outdated 2>/dev/null | tail -n +3 | sed 's/^/  /' || true
echo "== the suite, in this checkout, on the fresh venv"
"$work/venv/bin/python" -m pytest -p no:cacheprovider "$@"
rc=$?
echo "check_latest: the suite exited $rc"
exit "$rc"
