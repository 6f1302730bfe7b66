"""filter_service.faults: every reason raises FAULT on its own, and every one is documented."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdins.filter_service.faults import Fault, state_of
from sdins.protocol.contract import State

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("fault", list(Fault))
def test_every_fault_alone_is_state_fault(fault: Fault) -> None:
    assert state_of({fault}, converged=True) is State.FAULT
    assert state_of({fault}, converged=False) is State.FAULT


def test_no_fault_is_converged_or_aligning_by_sigma() -> None:
    assert state_of(set(), converged=True) is State.CONVERGED
    assert state_of(set(), converged=False) is State.ALIGNING


def test_every_fault_is_in_the_docs() -> None:
    readme = (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8")
    section = readme[readme.index("FAULT gives its reasons") :][:2500]
    for fault in Fault:
        assert f"`{fault.value}`" in section, f"docs/outputs.md does not explain the fault {fault.value!r}"
