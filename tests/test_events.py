"""One route out: the service's typed events, in order, to the sinks it was given; the outputs are sinks."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service import EpochClosed, ErectionService, EstimateReady, Recorder, ServiceEvent
from sdins.filter_service.config import ServiceConfig
from sdins.filter_service.outputs import CanSink, JsonLinesSink, Outputs
from sdins.filter_service.results import ErectFrames
from sdins.protocol.codec import Codec
from sdins.protocol.contract import Command, State
from sdins.protocol.transport import open_bus

CODEC = Codec.load()
SEED = 11


def _frames(seconds: float) -> list[can.Message]:
    """The emulator's frames of the baseline (IMU, truth), stamped with their sample's end."""
    sc = load_scenario("baseline")
    T = sc.period_s
    return [
        can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False, timestamp=(f.k + 1) * T)
        for f in FrameSource(sc, CODEC, SEED).next(round(seconds * sc.rate_hz))
    ]


def test_each_epoch_is_its_estimate_then_its_close_in_order_to_every_sink() -> None:
    a, b = Recorder(), Recorder()
    service = ErectionService(sinks=[a])
    service.attach(b)  # (one made after the service: the same events)
    returned = []
    for m in _frames(5.0):
        returned += service.handle(m)
    returned += service.finish()
    kinds = [type(e).__name__ for e in a.events]
    assert kinds == ["EstimateReady", "EpochClosed"] * 5, kinds
    assert a.events == b.events
    assert [r.epoch for r in a.results] == [1, 2, 3, 4, 5] and a.results == returned  # (the same objects)
    for est, r in zip(a.estimates, a.results, strict=True):
        assert est.epoch == r.epoch and np.array_equal(est.est_body_rad, r.est_body_rad), r.epoch
        assert est.sample_time_s is not None and est.sample_time_s <= r.t_s + 1e-9, (est, r.t_s)
    assert service.epochs_closed == 5


def test_max_epochs_is_the_services_and_nothing_is_taken_after_it() -> None:
    rec = Recorder()
    service = ErectionService(sinks=[rec], max_epochs=2)
    frames = _frames(5.0)
    for m in frames:
        service.handle(m)
    assert service.done and [r.epoch for r in rec.results] == [1, 2]
    total = service.rx.total
    assert service.handle(frames[0]) == [] and service.finish() == [] and service.rx.total == total
    with pytest.raises(ValueError, match="max_epochs"):
        ErectionService(max_epochs=-1)


def test_a_change_between_epochs_is_a_service_event_with_the_state_it_left() -> None:
    rec = Recorder()
    service = ErectionService(service=ServiceConfig(autostart=False), sinks=[rec])
    frame = CODEC.encode_frame("ERECT_Control", {"Command": int(Command.START)}, counter=0)
    service.handle(frame)
    (said,) = rec.said
    assert said.kind == "control" and "START obeyed" in said.detail, said
    assert said.state is State.ALIGNING and said.epochs == 0 and said.frames["OK"] == 0, said
    service.report("link_lost", "the port vanished")
    assert rec.said[-1].kind == "link_lost" and service.events[-1] == ("link_lost", "the port vanished")


def test_a_detached_or_closed_output_is_given_nothing_more(tmp_path: Path) -> None:
    service = ErectionService()
    outputs = Outputs(service, out=tmp_path / "e.jsonl")
    assert outputs in service.sinks
    outputs.close()
    assert outputs not in service.sinks
    outputs.close()  # (idempotent)
    with pytest.raises(ValueError):
        service.detach(outputs)


def test_the_can_sink_sends_the_estimate_at_once_and_the_rest_at_the_close() -> None:
    tx, rx = open_bus("virtual:events_can"), open_bus("virtual:events_can")
    try:
        sink = CanSink(tx, ErectFrames(CODEC))
        rec = Recorder()
        service = ErectionService(sinks=[rec])
        for m in _frames(1.0):
            service.handle(m)
        est, closed = rec.events
        assert isinstance(est, EstimateReady) and isinstance(closed, EpochClosed)

        def names() -> list[str]:
            out = []
            while (f := rx.recv(0)) is not None:
                out.append(CODEC.by_id[f.arbitration_id].name)
            return out

        sink.on_event(est)
        assert names() == ["ERECT_Estimate"]
        sink.on_event(closed)
        assert names() == ["ERECT_Sigma", "ERECT_Azimuth", "ERECT_Status", "ERECT_Counters", "ERECT_AzimuthState"]
        CanSink(tx, ErectFrames(CODEC)).on_event(closed)  # an epoch whose estimate a sink never sent: whole
        assert names()[:2] == ["ERECT_Estimate", "ERECT_Sigma"]
    finally:
        tx.shutdown()
        rx.shutdown()


def test_the_json_lines_sink_writes_an_event_from_the_event_alone(tmp_path: Path) -> None:
    sink = JsonLinesSink(tmp_path / "sub" / "e.jsonl")
    sink.link = lambda: {"lost": 2}
    sink.on_event(
        ServiceEvent("stale_input", "no IMU sample for 2 s", State.FAULT, ("stale_input",), {"OK": 9}, 4, 12.5)
    )
    sink.close()
    (line,) = (tmp_path / "sub" / "e.jsonl").read_text().splitlines()
    assert json.loads(line) == {
        "event": "stale_input",
        "time": 12.5,
        "state": "FAULT",
        "faults": ["stale_input"],
        "detail": "no IMU sample for 2 s",
        "epochs": 4,
        "frames": {"OK": 9},
        "link": {"lost": 2},
    }
