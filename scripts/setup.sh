#!/usr/bin/env bash
# Set up equigrasp in ./.venv from this checkout. Usage: bash scripts/setup.sh [EXTRAS]
#   bash scripts/setup.sh            # default install (ShadowHand, primitives, MuJoCo)
#   bash scripts/setup.sh all,test   # every hand and object set, plus the test tools
# torch is pinned to the CPU build (2.13.0); constraints.txt keeps every later pip call from
# replacing it with a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python="${PYTHON:-python3}"
"$python" - <<'PY'
import sys
if sys.version_info < (3, 11):
    sys.exit(f"equigrasp needs Python >= 3.11, this is {sys.version.split()[0]}; set PYTHON=python3.11")
PY
[ -x .venv/bin/python ] || "$python" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q torch==2.13.0
spec="."
[ -n "$extras" ] && spec=".[$extras]"
.venv/bin/python -m pip install -q -c constraints.txt -e "$spec"
.venv/bin/python -c "import torch, equigrasp; print(f'equigrasp {equigrasp.__version__} ready (torch {torch.__version__})')"
