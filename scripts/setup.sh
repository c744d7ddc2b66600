#!/usr/bin/env bash
# Create or reuse .venv and install everything simval needs. Idempotent; safe to run repeatedly.
#   - system libraries for off-screen rendering (EGL / OSMesa), installed with apt when missing (root or sudo)
#   - the Python packages of pyproject.toml (with the dev extras), torch pinned to the CPU wheel
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
need_apt=()
for lib in libEGL.so.1 libOSMesa.so.8 libGL.so.1; do
  if ! ldconfig -p 2>/dev/null | grep -q "$lib"; then
    case "$lib" in
      libEGL.so.1) need_apt+=(libegl1) ;;
      libOSMesa.so.8) need_apt+=(libosmesa6) ;;
      libGL.so.1) need_apt+=(libgl1) ;;
    esac
  fi
done
if [ ${#need_apt[@]} -gt 0 ] && command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo -n"
  echo "setup: installing system packages: ${need_apt[*]}"
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq "${need_apt[@]}" libgl1-mesa-dri >/dev/null \
    || echo "setup: warning: could not install ${need_apt[*]}; set MUJOCO_GL to a working backend" >&2
fi

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.simval-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ scripts/setup.sh -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first, pinned: the CPU wheel on these machines (an unpinned torch pulls a multi-GB CUDA build)
  .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
