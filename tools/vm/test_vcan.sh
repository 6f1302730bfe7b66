#!/usr/bin/env bash
# make test-vcan: the tests marked vcan (tests/test_vcan.py) run for real, against a vcan0 on a Debian
# kernel in a small VM (tools/vm/run_in_vm.sh), and their results printed with how many ran (not
# skipped). Where the VM cannot be had (not root, no apt, no qemu) it says why and runs them here,
# where they skip with that reason. Exit status: pytest's (in the VM or here); 124 the VM timed out.
set -uo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
TESTS=${VCAN_TESTS:-tests/test_vcan.py}
BUDGET_S=${VCAN_BUDGET_S:-780} # the tests' own limit in the VM (SIGINT: pytest still prints its summary)
SLACK=${SDINS_TEST_SLACK:-30}  # the tests' slack factor in the VM: its CPU is emulated, 20-35x slower
mkdir -p build
xml=build/vcan-junit.xml
rm -f "$xml"
if ! why=$(tools/vm/ensure.sh --check 2>&1); then
  tools/vm/ensure.sh || true
  why=$(tools/vm/ensure.sh --check 2>&1) || {
    echo "test-vcan: no VM here ($why): the vcan tests run on this host and skip with the reason"
    exec "$PY" -m pytest -m vcan "$TESTS" -p no:cacheprovider -rs
  }
fi
# the demo test's reference: the same demo over a pty, run on this host while the VM boots and runs
# the other tests; the test in the VM waits for its status file (tests/test_vcan.py's DEMO_ARGS)
ref=build/vcan-pty-demo
rm -rf "$ref"
mkdir -p "$ref"
("$PY" tests/test_vcan.py "$ref" > "$ref/run.log" 2>&1; echo "$?" > "$ref/status") &
ref_pid=$!
trap 'pkill -INT -P "$ref_pid" 2> /dev/null; wait "$ref_pid" 2> /dev/null' EXIT
echo "test-vcan: booting the VM (Debian kernel $(ls -1 /boot/vmlinuz-* | sort -V | tail -1 | sed 's|.*/vmlinuz-||'), vcan0) for $TESTS"
VM_TIMEOUT=$((BUDGET_S + 120)) tools/vm/run_in_vm.sh env SDINS_TEST_SLACK="$SLACK" SDINS_VCAN_PTY_DEMO="$PWD/$ref" \
  timeout -s INT "$BUDGET_S" "$PY" -m pytest -m vcan "$TESTS" -p no:cacheprovider -rA --durations=10 --junitxml="$xml"
"$PY" tools/vm/junit_summary.py "$xml" "$?"
