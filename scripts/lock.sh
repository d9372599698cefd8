#!/usr/bin/env bash
# Regenerate requirements/lock.txt: the exact versions scripts/setup.sh and .ci/run install.
#   bash scripts/lock.sh
# Resolves pyproject.toml with every extra, plus requirements/tools.in (pip, setuptools, wheel),
# for CPython 3.11 on x86-64 Linux, with uv (pinned below, installed into .cache/lock-tools).
# No pre-releases. torch resolves against the CPU wheel where one lies in /opt/wheels (its
# dependencies then are the CPU build's, not CUDA's), and is written as torch==2.13.0, which the
# CPU build (2.13.0+cpu) satisfies. Before committing a new lock, run scripts/check_latest.sh
# and the suite on the new set (docs/install.md).
set -euo pipefail
cd "$(dirname "$0")/.."
UV_VERSION=0.13.15
tools=.cache/lock-tools
[ -x "$tools/bin/uv" ] && "$tools/bin/uv" --version | grep -q " $UV_VERSION " || {
    python3 -m venv "$tools" && "$tools/bin/pip" install -q "uv==$UV_VERSION"; }
links=()
[ -d /opt/wheels ] && links=(--find-links /opt/wheels)
"$tools/bin/uv" pip compile pyproject.toml requirements/tools.in --all-extras \
    --python-version 3.11 --python-platform x86_64-manylinux_2_28 --prerelease disallow \
    --only-binary :all: "${links[@]}" --no-header --quiet -o requirements/lock.txt.new
{
    echo "# The locked install set of equigrasp: every runtime, extra, test and build dependency."
    echo "# Made by: bash scripts/lock.sh   (uv $UV_VERSION; CPython 3.11, x86-64 Linux)"
    echo "# Used as a pip constraints file by scripts/setup.sh and .ci/run; do not edit by hand."
    sed -E 's/^torch==([0-9.]+)\+cpu$/torch==\1/' requirements/lock.txt.new
} > requirements/lock.txt.tmp
rm requirements/lock.txt.new
mv requirements/lock.txt.tmp requirements/lock.txt
echo "wrote requirements/lock.txt ($(grep -c '^[a-z]' requirements/lock.txt) pinned packages)"
