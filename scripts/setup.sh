#!/usr/bin/env bash
# Set up shapo on a fresh machine, idempotently: the system library Open3D needs, a virtual environment in
# .venv, and exactly the package versions in requirements.lock (every direct and transitive dependency, installed
# with --no-deps so nothing is resolved here), then shapo itself. Safe to run again: it skips what is done.
set -euo pipefail
cd "$(dirname "$0")/.."

# Open3D's import needs libusb-1.0 (a system library, not a Python package). ldconfig lives in /sbin, which a
# user's PATH (or make's) may leave out.
export PATH="$PATH:/sbin:/usr/sbin"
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
# Reinstall only when the lock or pyproject.toml changed since the last successful install.
stamp=.venv/.shapo-installed
if [ ! -f "$stamp" ] || [ requirements.lock -nt "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing the locked versions into .venv (requirements.lock: torch==2.13.0 CPU, open3d-cpu==0.20.0, ...)"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -r requirements.lock 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e . 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  .venv/bin/python -m pip check >/dev/null || { .venv/bin/python -m pip check >&2; echo "setup: the locked set is inconsistent" >&2; exit 1; }
  touch "$stamp"
fi
.venv/bin/python -c "import open3d, torch, shapo_cli" || { echo "setup: import check failed" >&2; exit 1; }
