#!/usr/bin/env bash
# Set up shapo on a fresh machine, idempotently: the system library Open3D needs, a virtual environment in
# .venv, and the package with its test tools. Safe to run again: it skips what is already done.
set -euo pipefail
cd "$(dirname "$0")/.."

# Open3D's import needs libusb-1.0 (a system library, not a Python package).
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing libusb-1.0-0 (needed by Open3D)"
  if [ "$(id -u)" -eq 0 ]; then apt_get="apt-get"; else apt_get="sudo apt-get"; fi
  $apt_get install -y libusb-1.0-0 >/dev/null 2>&1 || { $apt_get update >/dev/null && $apt_get install -y libusb-1.0-0 >/dev/null; }
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
# Reinstall only when pyproject.toml changed since the last successful install.
stamp=.venv/.shapo-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing shapo and its dependencies into .venv (torch==2.13.0 CPU, open3d-cpu==0.20.0)"
  .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
  .venv/bin/python -m pip install --quiet -e '.[dev]'
  touch "$stamp"
fi
.venv/bin/python -c "import open3d, torch, shapo_cli" || { echo "setup: import check failed" >&2; exit 1; }
