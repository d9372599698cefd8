#!/usr/bin/env bash
# Set up equigrasp in ./.venv from this checkout, at the locked versions.
#   bash scripts/setup.sh            # default install (ShadowHand, primitives, MuJoCo)
#   bash scripts/setup.sh all,test   # every hand and object set, plus the test tools
# Every package comes from requirements/lock.txt (made by scripts/lock.sh), used as a pip
# constraints file: pip, setuptools and wheel first, then the CPU build of torch (2.13.0), then
# equigrasp built with those tools (--no-build-isolation) and its dependencies for EXTRAS.
# scripts/verify_lock.py then fails unless every installed package is one the lock pins.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python="${PYTHON:-python3}"
lock=requirements/lock.txt
"$python" - <<'PY'
import sys
if sys.version_info < (3, 11):
    sys.exit(f"equigrasp needs Python >= 3.11, this is {sys.version.split()[0]}; set PYTHON=python3.11")
PY
[ -x .venv/bin/python ] || "$python" -m venv .venv
# --only-binary: every dependency installs from a wheel (the lock holds only releases that have one for
# CPython 3.11 on x86-64 Linux); equigrasp itself is built from this checkout
pip=(.venv/bin/python -m pip install -q -c "$lock" --only-binary :all:)
"${pip[@]}" pip setuptools wheel
"${pip[@]}" torch==2.13.0
spec="."
[ -n "$extras" ] && spec=".[$extras]"
"${pip[@]}" --no-build-isolation -e "$spec"
.venv/bin/python scripts/verify_lock.py "$lock"
.venv/bin/python -c "import mujoco, torch, equigrasp; print(f'equigrasp {equigrasp.__version__} ready (torch {torch.__version__}, mujoco {mujoco.__version__})')"
