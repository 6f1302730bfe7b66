"""Rerun timelines of the service: truth and estimate, error with +-3 sigma, integrators, innovations,
NIS, frame classes and state, batched with ``send_columns`` and with a default blueprint.

``target`` is a ``.rrd`` path (headless file sink), ``"serve"`` or ``"serve:PORT"`` (a gRPC server
bound to 127.0.0.1 for viewers on this machine: the SDK's own ``serve_grpc`` listens on every interface,
so the rerun CLI's server is started with ``--bind 127.0.0.1`` and the recording streams to it), or
``"spawn"`` (start a viewer). Logging is per epoch and batched, so it costs nothing
measurable against the real-time budget even at a 1 kHz IMU (see ``sdins bench``).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sdins.protocol.units import RAD_TO_ARCSEC

from .model import STATE_NAMES
from .results import ANGLE_NAMES, EpochResult

log = logging.getLogger(__name__)

FLUSH_EPOCHS = 10
FLUSH_TIMEOUT_S = 5.0  # the most the close waits for rerun to write what it holds


def _blueprint() -> Any:
    import rerun.blueprint as rrb

    views = [rrb.TimeSeriesView(origin=f"/angles/{n}", name=f"{n}: estimate and truth [arcsec]") for n in ANGLE_NAMES]
    views += [
        rrb.TimeSeriesView(origin=f"/error/{n}", name=f"{n} error with +-3 sigma [arcsec]") for n in ANGLE_NAMES[1:]
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*views[:3]),
            rrb.Vertical(*views[3:]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/integrators", name="m1, m2 [m/s]"),
                rrb.TimeSeriesView(origin="/innovation", name="innovations [m/s] and NIS"),
                rrb.TimeSeriesView(origin="/frames", name="frame classes"),
                rrb.TimeSeriesView(origin="/state", name="state (0 WAITING .. 3 FAULT)"),
            ),
        ),
        collapse_panels=True,
    )


class RerunLogger:
    """Batches each epoch's values and sends them as columns.

    Parameters
    ----------
    target : str or Path
        ``FILE.rrd``, ``"serve"`` or ``"spawn"``.
    """

    def __init__(self, target: str | Path, application_id: str = "sdins_erection") -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(application_id)
        blueprint = _blueprint()
        text = str(target)
        self._server: subprocess.Popen[bytes] | None = None
        if text == "serve" or text.startswith("serve:"):
            port = int(text.partition(":")[2] or DEFAULT_SERVE_PORT)
            self._server = _start_local_server(port)
            self.url = f"rerun+http://127.0.0.1:{port}/proxy"
            self.rec.connect_grpc(self.url, default_blueprint=blueprint)
        elif text == "spawn":
            self.rec.spawn(default_blueprint=blueprint)
            self.url = "spawned viewer"
        else:
            path = Path(text)
            if path.suffix != ".rrd":
                raise ValueError(f"--rerun {text}: expected a .rrd file, 'serve' or 'spawn'")
            path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(path, default_blueprint=blueprint)
            self.url = str(path)
        self._t: list[float] = []
        self._cols: dict[str, list[float]] = defaultdict(list)
        self._epochs = 0

    def log(self, r: EpochResult) -> None:
        """Buffer one epoch; sent every few epochs."""
        nan = float("nan")
        i = len(self._t)
        self._t.append(r.t_s)
        values: dict[str, float] = {}
        arc = RAD_TO_ARCSEC
        for k, n in enumerate(ANGLE_NAMES):
            values[f"/angles/{n}/estimate"] = float(r.est_body_rad[k] * arc)
            values[f"/angles/{n}/truth"] = nan if r.truth_rad is None else float(r.truth_rad[k] * arc)
            if k:
                err = nan if r.truth_rad is None else float((r.est_body_rad[k] - r.truth_rad[k]) * arc)
                values[f"/error/{n}/error"] = err
                values[f"/error/{n}/plus_3_sigma"] = float(3 * r.sigma_body_rad[k] * arc)
                values[f"/error/{n}/minus_3_sigma"] = float(-3 * r.sigma_body_rad[k] * arc)
        values[f"/integrators/{STATE_NAMES[6]}"] = float(r.m[0])
        values[f"/integrators/{STATE_NAMES[7]}"] = float(r.m[1])
        if r.innovation is not None:
            values["/innovation/m1"] = float(r.innovation[0])
            values["/innovation/m2"] = float(r.innovation[1])
        values["/innovation/nis"] = nan if r.nis is None else float(r.nis)
        for name, count in r.frames.items():
            values[f"/frames/{name}"] = float(count)
        values["/state/state"] = float(int(r.state))
        values["/azimuth/sigma_arcsec"] = float(r.sigma_body_rad[0] * arc)
        floor = r.azimuth_floor_rad
        values["/azimuth/floor_arcsec"] = float(floor * arc) if math.isfinite(floor) else nan
        values["/azimuth/converged"] = float(r.azimuth_converged)
        if r.sway is not None:  # the adaptive filter's identified sway, with its 1-sigma band
            for key, sd, unit in (
                ("fn_hz", "fn_sigma_hz", None),
                ("tau_s", "tau_factor", "log"),
                ("sigma_v_mps", "sigma_v_factor", "log"),
            ):
                v, s = float(r.sway[key]), float(r.sway[sd])
                values[f"/sway/{key}/estimate"] = v
                values[f"/sway/{key}/minus_1_sigma"] = v / s if unit else v - s
                values[f"/sway/{key}/plus_1_sigma"] = v * s if unit else v + s
            values["/sway/models_alive"] = float(r.sway["models_alive"])
        for path, v in values.items():
            col = self._cols[path]
            col.extend([nan] * (i - len(col)))
            col.append(v)
        self._epochs += 1
        if self._epochs % FLUSH_EPOCHS == 0:
            self.flush()

    def flush(self) -> None:
        if not self._t:
            return
        rr = self.rr
        n = len(self._t)
        times = rr.TimeColumn("t", duration=np.asarray(self._t))
        for path, col in self._cols.items():
            col.extend([float("nan")] * (n - len(col)))
            rr.send_columns(
                path, indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(col)), recording=self.rec
            )
        self._t.clear()
        self._cols.clear()

    def close(self) -> None:
        self.flush()
        try:  # bounded: a sink that never drains must not keep the process from ending
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as exc:  # rerun raises its own error type when the timeout is reached
            log.warning("rerun: flush did not finish within %g s (%s)", FLUSH_TIMEOUT_S, exc)
        self.rec.disconnect()
        if self._server is not None:
            stop_server(self._server)


DEFAULT_SERVE_PORT = 9876


def _start_local_server(port: int, timeout_s: float = 10.0) -> subprocess.Popen[bytes]:
    """``rerun --serve-grpc --bind 127.0.0.1 --port PORT``, headless, once it listens."""
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe is None:
        raise ValueError("--rerun serve: the rerun executable (from rerun-sdk) is not installed")
    # its own process group: the venv's ``rerun`` is a wrapper that starts the real server as a child,
    # and ending the wrapper alone would leave the server holding the port
    proc = subprocess.Popen(
        [exe, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            stop_server(proc)
            raise ValueError(f"--rerun serve: the rerun server exited ({proc.returncode}); is port {port} in use?")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return proc
        time.sleep(0.1)
    stop_server(proc)
    raise ValueError(f"--rerun serve: no rerun server listening on 127.0.0.1:{port} after {timeout_s:g} s")


def stop_server(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> None:
    """End the server's whole process group (the wrapper and the real server): SIGTERM, then SIGKILL."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout_s)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:  # the group's other members end after the leader
                os.killpg(proc.pid, 0)
                time.sleep(0.05)
        except subprocess.TimeoutExpired:
            continue
        except ProcessLookupError:
            break
