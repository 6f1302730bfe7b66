"""Rerun timelines of the service: truth and estimate, error with +-3 sigma, integrators, innovations,
NIS, frame classes and state, batched with ``send_columns`` and with a default blueprint.

``target`` is a ``.rrd`` path (headless file sink), ``"serve[:PORT]"`` (a gRPC server for native
viewers on this machine), ``"web[:[HOST:]PORT]"`` (rerun's web viewer and its gRPC proxy, for a browser),
or ``"spawn"`` (start a viewer); a file and one server can go together. The SDK's own ``serve_grpc``
listens on every interface, so the servers are the rerun CLI's, started with ``--bind 127.0.0.1`` (another
address only with ``allow_remote``), as a child that ends with the service, and the recording streams to
them; a late viewer gets the history the server kept (``--server-memory-limit``, 256 MB by default).
Logging is per epoch and batched, so it costs nothing measurable against the real-time budget even at
a 1 kHz IMU (see ``sdins bench``).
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
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from sdins.protocol.children import death_signal
from sdins.protocol.units import RAD_TO_ARCSEC

from .model import STATE_NAMES
from .results import ANGLE_NAMES, EpochResult

log = logging.getLogger(__name__)

FLUSH_EPOCHS = 10
FLUSH_TIMEOUT_S = 5.0  # the most the close waits for rerun to write what it holds
DEFAULT_SERVE_PORT = 9876
DEFAULT_WEB_PORT = 9090  # rerun's own default for its web viewer
DEFAULT_SERVER_MEMORY_LIMIT = "256MB"  # what the server keeps for viewers that connect late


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
    target : str or Path, or a sequence of them
        ``FILE.rrd``, ``"serve[:PORT]"``, ``"web[:[HOST:]PORT]"`` or ``"spawn"``; a file and one server
        may go together (the recording is saved and streamed at once).
    allow_remote : bool
        Let ``web:HOST:PORT`` name an address that is not loopback (a warning is logged).
    memory_limit : str
        The web server's buffer for late viewers (rerun's ``--server-memory-limit``: the oldest data is
        dropped beyond it).
    """

    def __init__(
        self,
        target: str | Path | Sequence[str | Path],
        application_id: str = "sdins_erection",
        *,
        allow_remote: bool = False,
        memory_limit: str = DEFAULT_SERVER_MEMORY_LIMIT,
    ) -> None:
        import rerun as rr

        targets = [str(t) for t in ([target] if isinstance(target, str | Path) else target)]
        plan = plan_targets(targets, allow_remote=allow_remote, memory_limit=memory_limit)
        self.rr = rr
        self.rec = rr.RecordingStream(application_id)
        blueprint = _blueprint()
        self._server: subprocess.Popen[bytes] | None = None
        self.url = ""
        self.viewer_url: str | None = None  # web: the page to open in a browser
        sinks: list[Any] = []
        if plan.spawn:
            self.rec.spawn(default_blueprint=blueprint)
            self.url = "spawned viewer"
        if plan.rrd is not None:
            plan.rrd.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(plan.rrd))
            self.url = str(plan.rrd)
        if plan.serve is not None:
            self._server = _start_local_server(plan.serve)
            self.url = plan.serve.grpc_url
            sinks.append(rr.GrpcSink(plan.serve.grpc_url))
            if plan.serve.web_port is not None:
                self.viewer_url = plan.serve.viewer_url
        if sinks:
            self.rec.set_sinks(*sinks, default_blueprint=blueprint)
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


@dataclass(frozen=True)
class ServePlan:
    """A local rerun server: its gRPC proxy, and (``web``) its web viewer on ``web_port``."""

    host: str
    grpc_port: int
    web_port: int | None = None
    memory_limit: str = DEFAULT_SERVER_MEMORY_LIMIT

    @property
    def grpc_url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"rerun+http://{host}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"


@dataclass(frozen=True)
class TargetPlan:
    rrd: Path | None = None
    serve: ServePlan | None = None
    spawn: bool = False


def plan_targets(
    targets: Sequence[str],
    *,
    allow_remote: bool = False,
    memory_limit: str = DEFAULT_SERVER_MEMORY_LIMIT,
    option: str | None = None,
) -> TargetPlan:
    """What ``--rerun`` asks for, checked before anything starts: one ``.rrd`` file and one server at
    most (``serve`` or ``web``), or ``spawn`` alone. A port in use, a host that is not loopback without
    ``allow_remote``: ``ValueError`` with one line, naming ``option`` (the option the user typed, when
    a command asks for ``--rerun`` on its behalf, as ``sdins demo --web`` does) or ``--rerun``."""
    from .monitor import check_port_free, free_port, parse_listen, warn_if_remote

    if not targets:
        raise ValueError("--rerun: expected a .rrd file, serve[:PORT], web[:[HOST:]PORT] or spawn")
    rrd: Path | None = None
    serve: ServePlan | None = None
    spawn = False
    for text in targets:
        kind, _, rest = text.partition(":")
        if kind in ("serve", "web"):
            if serve is not None:
                raise ValueError(f"--rerun {text}: only one rerun server per run (serve or web)")
            if kind == "serve":
                listen = parse_listen(rest, f"--rerun {kind}", default_port=DEFAULT_SERVE_PORT)
                check_port_free(listen, f"--rerun {text}")
                serve = ServePlan(listen.host, listen.port or free_port(), memory_limit=memory_limit)
            else:
                said = option or f"--rerun {kind}"
                listen = parse_listen(rest, said, allow_remote=allow_remote, default_port=DEFAULT_WEB_PORT)
                check_port_free(listen, option or f"--rerun {text}")
                web_port = listen.port or free_port(listen.host)
                grpc_port = free_port(listen.host)
                warn_if_remote(listen, f"{option or '--rerun ' + text}: the rerun web viewer and its gRPC proxy")
                serve = ServePlan(listen.host, grpc_port, web_port, memory_limit)
        elif text == "spawn":
            spawn = True
        else:
            path = Path(text)
            if path.suffix != ".rrd":
                raise ValueError(f"--rerun {text}: expected a .rrd file, serve[:PORT], web[:[HOST:]PORT] or spawn")
            if rrd is not None:
                raise ValueError(f"--rerun {text}: only one .rrd file per run (and {rrd})")
            rrd = path
    if spawn and (rrd is not None or serve is not None or len(targets) > 1):
        raise ValueError("--rerun spawn: goes alone (a spawned viewer is its own sink)")
    return TargetPlan(rrd, serve, spawn)


def _rerun_executable() -> str | None:
    """The rerun binary: the one rerun-sdk ships in its ``rerun_cli`` package when it is there (so the
    server is this process's own child, which ends with it), else ``rerun`` on PATH (a wrapper)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        for folder in spec.submodule_search_locations:
            exe = Path(folder) / "rerun"
            if exe.is_file() and os.access(exe, os.X_OK):
                return str(exe)
    return shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")


def _start_local_server(plan: ServePlan, timeout_s: float = 10.0) -> subprocess.Popen[bytes]:
    """``rerun --serve-grpc`` (or ``--serve-web``) bound to ``plan.host``, headless, once it listens."""
    what = "web" if plan.web_port is not None else "serve"
    exe = _rerun_executable()
    if exe is None:
        raise ValueError(f"--rerun {what}: the rerun executable (from rerun-sdk) is not installed")
    args = [exe, "--bind", plan.host, "--port", str(plan.grpc_port)]
    ports = [plan.grpc_port]
    if plan.web_port is not None:
        args += ["--serve-web", "--web-viewer-port", str(plan.web_port), "--server-memory-limit", plan.memory_limit]
        ports.append(plan.web_port)
    else:
        args += ["--serve-grpc", "--server-memory-limit", plan.memory_limit]
    # its own process group: a ``rerun`` wrapper starts the real server as a child, and ending the
    # wrapper alone would leave the server holding the port
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        args,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=err,
        start_new_session=True,
        preexec_fn=death_signal(),
        env={**os.environ, "RERUN_ANALYTICS": "false"},
    )
    family = socket.AF_INET6 if ":" in plan.host else socket.AF_INET
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err.seek(0)
            tail = err.read().decode(errors="replace").strip().splitlines()[-1:] or [""]
            stop_server(proc)
            raise ValueError(
                f"--rerun {what}: the rerun server exited ({proc.returncode}) on {plan.host} ports "
                f"{', '.join(map(str, ports))}: {_plain(tail[0])}"
            )
        up = 0
        for port in ports:
            with socket.socket(family) as s:
                up += s.connect_ex((plan.host, port)) == 0
        if up == len(ports):
            err.close()
            return proc
        time.sleep(0.1)
    stop_server(proc)
    raise ValueError(f"--rerun {what}: no rerun server listening on {plan.host}:{ports} after {timeout_s:g} s")


def _plain(line: str) -> str:
    """A log line without its terminal colour codes."""
    import re

    return re.sub(r"\x1b\[[0-9;]*m", "", line)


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
