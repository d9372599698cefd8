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
"$work/venv/bin/python" "$root/scripts/verify_lock.py" --report "$root/requirements/lock.txt"
echo "== newer releases that the ranges (ours or our dependencies') keep out"
"$work/venv/bin/python" -m pip list --outdated 2>/dev/null | tail -n +3 | sed 's/^/  /' || true
echo "== the suite, in this checkout, on the fresh venv"
"$work/venv/bin/python" -m pytest -p no:cacheprovider "$@"
rc=$?
echo "check_latest: the suite exited $rc"
exit "$rc"
