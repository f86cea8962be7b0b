#!/usr/bin/env bash
# Installs curiosity into ./.venv (created if missing). Safe to re-run.
# torch==2.13.0 goes first: it is a CPU wheel on this project's machines, and an unpinned torch
# would pull a multi-GB CUDA build. On a GPU node, install your CUDA torch first instead; any
# torch >=2.4,<3 satisfies the project.
set -euo pipefail
cd "$(dirname "$0")"
PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -e ".[dev]"
echo "installed into $(pwd)/.venv"
