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
echo "test-vcan: booting the VM (Debian kernel $(ls -1 /boot/vmlinuz-* | sort -V | tail -1 | sed 's|.*/vmlinuz-||'), vcan0) for $TESTS"
VM_TIMEOUT=$((BUDGET_S + 120)) tools/vm/run_in_vm.sh env SDINS_TEST_SLACK="$SLACK" \
  timeout -s INT "$BUDGET_S" "$PY" -m pytest -m vcan "$TESTS" -p no:cacheprovider -rA --durations=10 --junitxml="$xml"
rc=$?
"$PY" - "$xml" "$rc" << 'PY'
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

path, rc = Path(sys.argv[1]), int(sys.argv[2])
if not path.exists():
    sys.exit(f"test-vcan: no results came back from the VM (status {rc})")
suite = ET.parse(path).getroot().find("testsuite")
assert suite is not None
n, skipped = int(suite.get("tests", 0)), int(suite.get("skipped", 0))
failed = int(suite.get("failures", 0)) + int(suite.get("errors", 0))
print(f"test-vcan: {n - skipped} vcan tests run in the VM (not skipped), {n - skipped - failed} passed, "
      f"{failed} failed, {skipped} skipped; {float(suite.get('time', 0)):.0f} s in the VM")
if n - skipped == 0:
    sys.exit("test-vcan: not one vcan test ran in the VM")
PY
prc=$?
[ "$rc" = 0 ] && [ "$prc" != 0 ] && rc=$prc
exit "$rc"
