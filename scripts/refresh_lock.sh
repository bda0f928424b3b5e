#!/usr/bin/env bash
# Refresh requirements.lock: resolve pyproject.toml's ranges afresh in a throw-away venv, run the default test
# suite there (it holds the object digest table, tests/data/object_digests.json, which fails on any change to the
# procedural objects), and only if it passes, write the new lock. Usage: scripts/refresh_lock.sh [--slow]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
tmp=$(mktemp -d /tmp/shapo-lock.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet "torch==2.13.0" "setuptools>=77"
"$tmp/venv/bin/python" -m pip install --quiet --no-build-isolation -e '.[dev]'
# the default suite (and the slow one with --slow) on the fresh set, this checkout's code
"$tmp/venv/bin/python" -m pytest -q -p no:cacheprovider
if [ "${1:-}" = "--slow" ]; then "$tmp/venv/bin/python" -m pytest -q -p no:cacheprovider -m slow; fi
{
  sed -n '1,/^# torch==/p' requirements.lock
  "$tmp/venv/bin/python" -m pip freeze --exclude-editable | sed 's/^torch==\(.*\)+cpu$/torch==\1/' | grep -v '^setuptools=='
  "$tmp/venv/bin/python" -m pip freeze --all | grep '^setuptools=='
} > "$tmp/requirements.lock"
mv "$tmp/requirements.lock" requirements.lock
# the editable install pointed the throw-away venv at this checkout; reinstall into .venv on the next setup
echo "requirements.lock refreshed; run scripts/setup.sh (or make test) to install it into .venv"
