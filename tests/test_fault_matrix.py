"""The fault matrix: each fault on a 90 s baseline run at 100 Hz with its expected outcome asserted, and
the markdown table of what happened written to ``results/fault_matrix.md`` (``SDINS_RESULTS`` overrides)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sdins.emulator.scenario import Faults, Stuck, Window, load_scenario
from sdins.protocol.contract import State
from sdins.protocol.receive import FrameClass
from sdins.protocol.units import RAD_TO_ARCSEC
from sdins.tools.harness import RunResult, run_scenario

ROWS: dict[str, str] = {}
NORMAL_CONVERGENCE_S = 50  # loss-free: CONVERGED (sigma <= 10 arcsec) at 43 s for this seed


def _run(faults: Faults) -> RunResult:
    return run_scenario(load_scenario("baseline").replace(faults=faults), seed=7, duration_s=91.0)


def _row(name: str, r: RunResult, outcome: str) -> None:
    states = [e.state for e in r.epochs]
    conv = next((i + 1 for i, s in enumerate(states) if s is State.CONVERGED), None)
    faults = [i + 1 for i, s in enumerate(states) if s is State.FAULT]
    err = r.errors()[-1, 1:] * RAD_TO_ARCSEC
    sig = r.sigmas()[-1, 1:] * RAD_TO_ARCSEC
    c = r.service.rx.counts
    fault_span = f"{faults[0]}-{faults[-1]} s ({len(faults)})" if faults else "-"
    ROWS[name] = (
        f"| {name} | {conv if conv else 'never'} s | {fault_span} "
        f"| {err[0]:+.1f} / {err[1]:+.1f} | {sig[0]:.1f} / {sig[1]:.1f} | {c[FrameClass.OK_SOME_LOST]} | "
        f"{c[FrameClass.REPEATED]} | {c[FrameClass.WRONG_CRC]} | {outcome} |"
    )


def _converges_normally(r: RunResult) -> None:
    states = [e.state for e in r.epochs]
    conv = next((i + 1 for i, s in enumerate(states) if s is State.CONVERGED), None)
    assert conv is not None and conv <= NORMAL_CONVERGENCE_S, f"CONVERGED at {conv}"
    err, sig = r.errors()[-1, 1:], r.sigmas()[-1, 1:]
    assert np.all(np.abs(err) < 3 * sig), f"final error {err * RAD_TO_ARCSEC} arcsec, sigma {sig * RAD_TO_ARCSEC}"


@pytest.mark.parametrize(
    ("name", "faults"),
    [
        ("none", Faults()),
        ("drop 1 %", Faults(drop_rate=0.01)),
        ("drop 10 %", Faults(drop_rate=0.10)),
        ("drop 30 %", Faults(drop_rate=0.30)),
        ("duplicates 5 %", Faults(duplicate_rate=0.05)),
        ("reorder 5 %", Faults(reorder_rate=0.05)),
        ("bad CRC 5 %", Faults(bad_crc_rate=0.05)),
    ],
)
def test_random_faults_converge_normally_without_fault(name: str, faults: Faults) -> None:
    r = _run(faults)
    _converges_normally(r)
    assert all(e.state is not State.FAULT for e in r.epochs)
    log_sensitive = r.service.rx.counts
    if faults.bad_crc_rate:
        assert log_sensitive[FrameClass.WRONG_CRC] > 0
    if faults.duplicate_rate:
        assert log_sensitive[FrameClass.REPEATED] > 0
    _row(name, r, "converges in the normal time, no FAULT")


def test_burst_of_50_resyncs_within_one_epoch() -> None:
    r = _run(Faults(burst=(Window(at_s=30.0, duration_s=0.5),)))  # 50 samples, every frame
    assert all(e.updated for e in r.epochs[29:32])  # the epochs around the burst still update
    assert r.epochs[30].r_extra is None and r.epochs[31].r_extra is None  # the sums resynced the same epoch
    _converges_normally(r)
    _row("burst of 50 samples", r, "resync within the epoch (running sums), no FAULT")


def test_imu_restart_resyncs_without_fault() -> None:
    r = _run(Faults(restart_s=(30.0,)))
    assert len(r.epochs) == 91 and r.service.native.pairer.stats.restarts == 1
    assert all(e.state is not State.FAULT for e in r.epochs)
    _converges_normally(r)
    _row("IMU restart at 30 s", r, "index and counters reset; no sample lost, no FAULT")


def test_five_seconds_of_silence_raise_fault_that_clears() -> None:
    r = _run(Faults(silence=(Window(at_s=30.0, duration_s=5.0),)))
    states = [e.state for e in r.epochs]
    assert State.FAULT in states[30:36]  # raised during the silence
    assert all(s is not State.FAULT for s in states[37:])  # and cleared within two epochs of its end
    _converges_normally(r)
    _row("silence 5 s", r, "FAULT (missing epochs) raised and cleared; reconverges")


def test_a_stuck_axis_is_detected_by_the_nis() -> None:
    r = _run(Faults(stuck=(Stuck(axis="DV_Z", at_s=30.0, duration_s=5.0),)))
    states = [e.state for e in r.epochs]
    assert State.FAULT in states[30:42]  # the NIS beyond its 99.9 % bound for 3 epochs
    assert all(s is not State.FAULT for s in states[:30])
    err = r.errors()[-1, 1] * RAD_TO_ARCSEC
    # the IMU reported the stuck counts in its running sums too: the velocity lost stays lost, and the
    # estimate keeps the offset until a RESET (recorded here, not hidden)
    _row("DV_Z stuck 5 s", r, f"FAULT raised (NIS); beta keeps {err:+.0f} arcsec until RESET")


def teardown_module() -> None:
    out = Path(os.environ.get("SDINS_RESULTS", "results")) / "fault_matrix.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Fault matrix (baseline, 100 Hz, seed 7, 90 s; generated by tests/test_fault_matrix.py)",
        "",
        "| fault | CONVERGED at | FAULT epochs | final error beta / gamma [arcsec] | final sigma [arcsec] "
        "| OK_SOME_LOST | REPEATED | WRONG_CRC | outcome |",
        "|---|---|---|---|---|---|---|---|---|",
        *ROWS.values(),
        "",
    ]
    out.write_text("\n".join(lines), encoding="utf-8")
