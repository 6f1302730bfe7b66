"""filter_service.realtime: the garbage collector off the live service's clock."""

from __future__ import annotations

import gc
import threading
import weakref

import pytest

from sdins.emulator.emulate import Emulator
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.live import run_live
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.realtime import PacedCollector
from sdins.filter_service.service import ErectionService
from sdins.protocol.transport import open_bus


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref[_Node]:
    """A reference cycle nobody holds: only the cyclic collector frees it."""
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


@pytest.fixture
def collector_as_found():
    """Every test leaves the collector as it found it (on, nothing frozen)."""
    assert gc.isenabled() and gc.get_freeze_count() == 0, "the collector was not on when the test began"
    yield
    assert gc.isenabled(), "automatic collection was left off"
    assert gc.get_freeze_count() == 0, "objects were left frozen"


def test_automatic_collection_is_off_inside_and_collect_frees_cycles_when_due(collector_as_found) -> None:
    # (no sleeps: an interval of an hour is never due inside the test, after_s=0 always is)
    with PacedCollector(interval_s=3600.0) as c:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0  # what was alive at entry is out of the collector's way
        ref = _cycle()
        assert not c.due() and not c.collect(), "a collection ran before interval_s had passed"
        assert ref() is not None
        assert c.due(after_s=0.0) and c.collect(after_s=0.0)
        assert ref() is None, "the cycle made inside was not collected"
        assert c.collections == 1 and 0.0 < c.longest_s <= c.total_s
        assert not c.collect(), "the interval did not start again after a collection"
    assert not c.collect(after_s=0.0)  # outside: never


def test_nested_users_share_one_freeze_and_the_last_restores(collector_as_found) -> None:
    outer = PacedCollector()
    with outer:
        with PacedCollector():
            assert not gc.isenabled()
        assert not gc.isenabled() and gc.get_freeze_count() > 0, "the inner user restored it too early"
    gc.disable()
    try:
        with PacedCollector():
            pass
        assert not gc.isenabled(), "turned on a collector that was off before"
    finally:
        gc.enable()


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1"])
def test_a_bad_interval_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="interval_s must be a finite number of seconds > 0"):
        PacedCollector(bad)  # type: ignore[arg-type]


def test_a_live_run_collects_after_each_epoch_and_gives_the_collector_back(collector_as_found, monkeypatch) -> None:
    from sdins.filter_service import live

    monkeypatch.setattr(live, "COLLECT_EVERY_S", 1e-9)  # (queued frames close the epochs within ms)
    tx, rx = open_bus("virtual:realtime_live"), open_bus("virtual:realtime_live")
    try:
        Emulator(load_scenario("baseline"), tx, seed=1, speed=None).run(4.0)  # queued at rx
        service = ErectionService()
        outputs = Outputs(service)
        result = run_live(service, rx, outputs, stop=threading.Event(), idle_exit_s=0.2)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert outputs.epochs == 4
    assert result.collections == 4 and result.longest_collection_s > 0.0
