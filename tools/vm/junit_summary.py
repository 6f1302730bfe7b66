"""The line ``make test-vcan`` prints of the VM's pytest run, read from its JUnit XML: how many vcan
tests ran (not skipped), passed, failed and skipped, and the status to exit with (pytest's; 1 when
not one test ran, or no results came back).

>>> import tempfile, pathlib
>>> p = pathlib.Path(tempfile.mkdtemp()) / "j.xml"
>>> _ = p.write_text('<testsuites><testsuite tests="6" skipped="1" failures="1" errors="0" time="301.5"/></testsuites>')
>>> summary(p, 1)
('test-vcan: 5 vcan tests run in the VM (not skipped), 4 passed, 1 failed, 1 skipped; 302 s in the VM', 1)
>>> summary(p.with_name("none.xml"), 124)[1]
124
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def summary(path: Path, status: int) -> tuple[str, int]:
    """The line, and the status to exit with, for the JUnit XML at ``path`` and pytest's ``status``."""
    if not path.exists():
        return f"test-vcan: no results came back from the VM (status {status})", status or 1
    root = ET.parse(path).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    if suite is None:
        return f"test-vcan: {path} holds no test suite (status {status})", status or 1
    n, skipped = int(suite.get("tests", 0)), int(suite.get("skipped", 0))
    failed = int(suite.get("failures", 0)) + int(suite.get("errors", 0))
    line = (
        f"test-vcan: {n - skipped} vcan tests run in the VM (not skipped), {n - skipped - failed} passed, "
        f"{failed} failed, {skipped} skipped; {float(suite.get('time', 0)):.0f} s in the VM"
    )
    if n - skipped == 0:
        return line + "\ntest-vcan: not one vcan test ran in the VM", status or 1
    return line, status


def main(argv: list[str]) -> int:
    line, status = summary(Path(argv[0]), int(argv[1]))
    print(line)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
