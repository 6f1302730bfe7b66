"""What authentication costs (``sdins bench --only auth``): a secured frame's check beside the E2E CRC
check it comes on top of, the signing of an output, and the epoch's latency with the keys and without.

All in this process, on the same frames both ways: the check times are the mean over ``n`` frames; the
latency is from the epoch's closing frame handed to the service to its last output sent (its
ERECT_Estimate, ERECT_Status and, signed, their ERECT_Authenticator frames), over the same run."""

from __future__ import annotations

import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import can
import numpy as np

from sdins.emulator.frames import FrameSource
from sdins.emulator.scenario import load_scenario
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.codec import Codec
from sdins.protocol.contract import ERECT_CONTROL_ID, ERECT_CONTROL_SECURED_ID, ERECT_ESTIMATE_ID
from sdins.protocol.control import command_frame
from sdins.protocol.e2e import e2e_crc
from sdins.protocol.secoc import (
    FreshnessCounter,
    FreshnessVerifier,
    OutputSigner,
    OutputVerifier,
    authenticator_frame,
    control_frame,
)
from sdins.protocol.transport import open_bus

KEY = bytes(range(16))  # (a benchmark's key: the cost does not depend on it)


def _per_frame_us(fn: Any, items: list[Any]) -> float:
    t0 = time.perf_counter()
    for x in items:
        fn(x)
    return (time.perf_counter() - t0) / len(items) * 1e6


def bench_checks(n: int = 20_000, seed: int = 1) -> dict[str, float]:
    """Per frame, us: the E2E CRC check of an ``ERECT_Control``; a secured one's check, authentic (one
    CMAC) and forged (every candidate freshness: the most CMACs a frame costs); an output's signing and
    a consumer's check of it."""
    rng = np.random.default_rng(seed)
    codec = Codec.load()
    plain = [bytes(command_frame("reset", counter=k % 15, codec=codec).data) for k in range(n)]
    crc_us = _per_frame_us(lambda d: d[0] == e2e_crc(ERECT_CONTROL_ID, d), plain)
    signed = [control_frame(KEY, 2, k + 1) for k in range(n)]
    v = FreshnessVerifier(KEY)
    ok_us = _per_frame_us(lambda d: v.check_control(ERECT_CONTROL_SECURED_ID, d), signed)
    forged = [bytes([2]) + rng.bytes(7) for _ in range(n)]
    forged_us = _per_frame_us(lambda d: v.check_control(ERECT_CONTROL_SECURED_ID, d), forged)
    data = rng.bytes(8)
    sign_us = _per_frame_us(lambda k: authenticator_frame(KEY, ERECT_ESTIMATE_ID, data, k), list(range(1, n + 1)))
    consumer = OutputVerifier(KEY)
    pairs = [authenticator_frame(KEY, ERECT_ESTIMATE_ID, data, k) for k in range(1, n + 1)]

    def check(auth: bytes) -> None:
        consumer.feed(ERECT_ESTIMATE_ID, data)
        consumer.feed(0x206, auth)

    verify_us = _per_frame_us(check, pairs)
    if consumer.counts["passed"] != n or v.last[ERECT_CONTROL_SECURED_ID] != n:
        raise RuntimeError(f"the benchmark's frames did not pass: {consumer.counts}")
    return {
        "frames": n,
        "e2e_crc_us": crc_us,
        "secured_ok_us": ok_us,
        "secured_forged_us": forged_us,
        "output_sign_us": sign_us,
        "output_verify_us": verify_us,
    }


def bench_epoch_latency(seconds: float = 120.0, seed: int = 3) -> dict[str, Any]:
    """The baseline at 100 Hz through the service, as fast as it takes it, with an output key and without:
    the epoch's closing frame handed to the service -> its outputs sent (virtual bus), ms."""
    codec = Codec.load()
    frames = [
        can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)
        for f in FrameSource(load_scenario("baseline"), codec, seed=seed).next(round(seconds * 100))
    ]
    out: dict[str, Any] = {}
    with TemporaryDirectory() as tmp:
        for name, signer in (
            ("off", None),
            ("on", OutputSigner(KEY, FreshnessCounter(Path(tmp) / "o.fv", reserve=4096))),
        ):
            svc = ErectionService(codec=codec, control_verifier=FreshnessVerifier(KEY) if signer else None,
                                  output_signer=signer)  # fmt: skip
            bus = open_bus(f"virtual:bench_auth_{name}")
            outputs = Outputs(svc, bus=bus)
            lat = []
            try:
                for msg in frames:
                    t0 = time.perf_counter()
                    if svc.handle(msg):  # (the epoch's frames went out inside, to the outputs)
                        lat.append((time.perf_counter() - t0) * 1e3)
            finally:
                outputs.close()
                bus.shutdown()
            a = np.asarray(lat)
            out[name] = {"epochs": int(a.size), "p50_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99))}
    return out
