"""tools/vm's Python (make test-vcan's): the summary line read from the VM's JUnit XML, and the status it
gives, for a run that passed, failed, skipped every test, or sent back nothing."""

from __future__ import annotations

import doctest
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("junit_summary", ROOT / "tools" / "vm" / "junit_summary.py")
assert _spec is not None and _spec.loader is not None
junit = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(junit)


def _xml(tmp: Path, tests: int, skipped: int, failures: int) -> Path:
    path = tmp / "vcan-junit.xml"
    path.write_text(
        f'<testsuites><testsuite name="pytest" tests="{tests}" skipped="{skipped}" failures="{failures}" '
        'errors="0" time="12.4"/></testsuites>'
    )
    return path


def test_its_docstring_examples_run() -> None:
    result = doctest.testmod(junit)
    assert result.attempted >= 2 and result.failed == 0


@pytest.mark.parametrize(
    ("tests", "skipped", "failures", "status", "want_status", "ran"),
    [(6, 0, 0, 0, 0, 6), (6, 0, 2, 1, 1, 6), (6, 6, 0, 0, 1, 0), (6, 6, 0, 5, 5, 0)],
)
def test_the_line_and_status(
    tmp_path: Path, tests: int, skipped: int, failures: int, status: int, want_status: int, ran: int
) -> None:
    line, got = junit.summary(_xml(tmp_path, tests, skipped, failures), status)
    assert got == want_status
    assert line.startswith(f"test-vcan: {ran} vcan tests run in the VM (not skipped), {ran - failures} passed")
    assert ("not one vcan test ran" in line) == (ran == 0)


def test_no_results_is_a_failure_even_when_the_vm_said_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert junit.main([str(tmp_path / "missing.xml"), "0"]) == 1
    assert "no results came back from the VM (status 0)" in capsys.readouterr().out
