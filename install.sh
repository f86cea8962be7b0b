#!/usr/bin/env bash
# Installs curiosity into ./.venv (created if missing). Safe to re-run.
#   bash install.sh             Python packages: torch, the project, its launchers and test tools,
#                               and Mesa's OpenGL/EGL from Debian where missing (the 3-D maze)
#   bash install.sh --services  also the Debian packages the service tests start on 127.0.0.1
#                               (PostgreSQL, SLURM with munge); needs root and apt-get
# torch==2.13.0 goes first: it is a CPU wheel on this project's machines, and an unpinned torch
# would pull a multi-GB CUDA build. On a GPU node, install your CUDA torch first instead; any
# torch >=2.4,<3 satisfies the project.
set -euo pipefail
cd "$(dirname "$0")"
if [ "${1:-}" = "--services" ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq postgresql slurm-wlm munge > /dev/null
  echo "installed PostgreSQL, SLURM and munge"
fi
# The 3-D maze renders with OpenGL, headless through Mesa's EGL: install those libraries where missing.
libs=$(ldconfig -p)
if ! grep -q "libEGL_mesa.so.0" <<< "$libs" || ! grep -q "libGLU.so.1" <<< "$libs"; then
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglu1-mesa > /dev/null
    echo "installed Mesa's OpenGL and EGL (for env=maze)"
  else
    echo "env=maze needs OpenGL with EGL: install libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libglu1-mesa (as root)" >&2
  fi
fi
PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -e ".[dev]"
# Super Mario Bros: the 9.x releases declare Python >= 3.13 but work on 3.11, and nes-py's pyglet pin
# (human rendering only) would clash; nes-py compiles (~30 s, g++ and cmake). The ROM ships with it.
.venv/bin/python -m pip install --quiet --ignore-requires-python --no-deps nes-py==9.0.1 gym-super-mario-bros==9.1.0
echo "installed into $(pwd)/.venv"
