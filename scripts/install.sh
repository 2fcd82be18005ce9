#!/usr/bin/env bash
# One-step set-up on a fresh machine: a virtualenv in .venv with visrep and its suites.
# A CPU machine gets the CPU torch wheel (a bare `torch` requirement would pull a multi-GB CUDA build);
# a GPU user installs their own torch into .venv first (or sets VISREP_TORCH="torch==X+cuYYY") and
# this script keeps it.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/python -m pip install -q "${VISREP_TORCH:-torch==2.13.0}"
fi
.venv/bin/python -m pip install -q -e ".[dmc,box2d,dev,imitation,driving,vizdoom,analysis,stats,ray]"
# dm_control renders headless through EGL; Debian ships it as libegl1 (+ Mesa drivers).
if ! ldconfig -p 2>/dev/null | grep -q "libEGL.so.1"; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null
  else
    echo "warning: libEGL not found; dm_control pixels need it (apt-get install libegl1) or MUJOCO_GL=osmesa" >&2
  fi
fi
echo "visrep installed in .venv ($(.venv/bin/python -c 'import torch; print("torch", torch.__version__)'))"
