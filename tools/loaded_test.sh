#!/usr/bin/env bash
# The suite with every core kept busy by another process (a loaded host): `make test-loaded`.
# One busy loop per core runs at the same priority as the tests for the whole run, then is ended.
# Extra arguments go to pytest (e.g. `tools/loaded_test.sh -m slow tests/test_stall.py`).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
n=$(nproc)
pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null || true; wait "${pids[@]}" 2>/dev/null || true; }
trap cleanup EXIT
for _ in $(seq "$n"); do
  "$PY" -c 'while True: pass' &
  pids+=("$!")
done
echo "loaded_test: $n busy loop(s) beside the suite (pids ${pids[*]})"
"$PY" -m pytest "$@"
