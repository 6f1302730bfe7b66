"""Where each epoch goes: the bus (the ERECT frames), a JSON-lines file, rerun, and a status line;
the events to the JSON lines and the log. :class:`Outputs` is the service's sink (:mod:`.sink`): the
service pushes the estimate and its events to it, and the run loops (:mod:`.live`) hand on the results
:meth:`~.service.ErectionService.handle` returns."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import can

from sdins.protocol.progress import Progress

from .results import EpochResult, ErectFrames, FloatArray, angles_arcsec
from .service import ErectionService

if TYPE_CHECKING:
    from .monitor import Listen, ServiceMonitor
    from .rerun_log import RerunLogger

log = logging.getLogger(__name__)


SERIAL_REFUSALS = ("bad_checksum", "invalid_status", "beyond_limits", "cut_short", "missing_item")


def frames_text(feed: Mapping[str, object] | None, total: int, rejected: int) -> str:
    """The status line's frame counts: a serial line's datagrams, those refused by reason and its noise
    bytes; else the contract's frames (``total``, ``rejected``).

    >>> frames_text({"link": "serial", "frames": {"datagrams": 900, "bad_checksum": 3, "noise_bytes": 114}}, 0, 0)
    'datagrams 900 rejected 3 (bad_checksum 3) noise 114 bytes'
    >>> frames_text(None, 3600, 2)
    'frames 3600 rejected 2'
    """
    if feed is not None and feed.get("link") == "serial":
        f = _table(feed.get("frames"))
        why = {k: f[k] for k in SERIAL_REFUSALS if f.get(k)}
        reasons = f" ({', '.join(f'{k} {v}' for k, v in why.items())})" if why else ""
        noise = f.get("noise_bytes", 0)
        return f"datagrams {f.get('datagrams', 0)} rejected {sum(why.values())}{reasons} noise {noise} bytes"
    return f"frames {total} rejected {rejected}"


def loss_text(feed: Mapping[str, object] | None) -> str:
    """The status line's account of a feed's losses (empty on a clean stream): samples bridged, and
    the share of the level's sigma they cost.

    >>> loss_text({"samples": {"bridged": 223, "sigma_share": {"beta": 0.41, "gamma": 0.4}}})
    '  bridged 223 (41% of sigma)'
    """
    samples = _table((feed or {}).get("samples"))
    n = samples.get("bridged")
    if not n:
        return ""
    share = _table(samples.get("sigma_share"))
    worst = max(share.values(), default=None)
    return f"  bridged {n}" + ("" if worst is None else f" ({100 * worst:.0f}% of sigma)")


def _table(value: object) -> Mapping[str, Any]:
    """A JSON object's table (a mapping), or an empty one for anything else (a status line never fails)."""
    return value if isinstance(value, Mapping) else {}


class Outputs:
    """Where each epoch goes: the bus, a JSON-lines file, rerun, and a status line; events (a lost
    link, no input) go to the JSON lines and the log. The service's :class:`~.sink.Sink`: it pushes the
    estimate (sent at once) and its events here; the run loops hand on what it returns (:meth:`emit`)."""

    def __init__(
        self,
        service: ErectionService,
        *,
        bus: can.BusABC | None = None,
        out: str | Path | None = None,
        rerun: str | Sequence[str] | None = None,
        status: Progress | None = None,
        total_s: float | None = None,
        metrics: Listen | None = None,
        allow_remote: bool = False,
        rerun_memory_limit: str | None = None,
        live: bool = False,
    ) -> None:
        self.service = service
        self.bus = bus
        self.status = status
        self.total_s = total_s
        self.send_failed = 0
        self.estimate_sent_at = 0.0
        self.frames = ErectFrames(service.codec, signer=service.output_signer)
        service.sink = self
        self.epochs = 0
        self.last: EpochResult | None = None
        self.link: Callable[[], dict[str, Any] | None] = lambda: None
        self._file: IO[str] | None = None
        self.live = live
        self.rerun: RerunLogger | None = None
        self.monitor: ServiceMonitor | None = None
        try:  # (the servers first: a port in use is refused before any file is made)
            if metrics is not None:
                from .monitor import ServiceMonitor

                self.monitor = ServiceMonitor(metrics)
            if rerun is not None:
                from .rerun_log import DEFAULT_SERVER_MEMORY_LIMIT, RerunLogger

                self.rerun = RerunLogger(
                    rerun, allow_remote=allow_remote, memory_limit=rerun_memory_limit or DEFAULT_SERVER_MEMORY_LIMIT
                )
            if out is not None:
                path = Path(out)
                path.parent.mkdir(parents=True, exist_ok=True)
                self._file = path.open("w", encoding="utf-8")
        except BaseException:
            self.close()
            raise

    def _send(self, msg: can.Message) -> None:
        assert self.bus is not None
        try:
            self.bus.send(msg, timeout=0.1)
        except can.CanError:
            self.send_failed += 1

    def estimate(self, epoch: int, est_body_rad: FloatArray) -> None:
        """Epoch ``epoch``'s ERECT_Estimate, sent as soon as the filter has it (the sink's estimate)."""
        if self.bus is None:
            return
        for msg in self.frames.signed([self.frames.estimate(epoch, est_body_rad)]):
            self._send(msg)
        self.estimate_sent_at = time.time()
        arrived = self.service.last_sample_time
        if self.monitor is not None and self.live and arrived is not None:  # from the closing sample's arrival
            self.monitor.latency(max(0.0, self.estimate_sent_at - arrived))

    def emit(self, results: Iterable[EpochResult]) -> None:
        for r in results:
            if self.bus is not None:
                # the estimate went out already (estimate_sent: to this sink, which has had a bus since it
                # was made); a result closed before these outputs were attached is sent whole
                sent = r.estimate_sent
                for msg in self.frames.signed(self.frames.frames(r, estimate=not sent)):
                    self._send(msg)
                if not sent:
                    self.estimate_sent_at = time.time()
            if self._file is not None or self.monitor is not None:
                record = r.to_json()
                link = self.link()
                if link is not None:
                    record["link"] = link
                if self._file is not None:
                    self._file.write(json.dumps(record) + "\n")
                    self._file.flush()
                if self.monitor is not None:
                    self.monitor.epoch(record)
            if self.rerun is not None:
                self.rerun.log(r)
            self.epochs += 1
            self.last = r
            self.show_status(r)

    def event(self, kind: str, detail: str) -> None:
        """A state change between epochs: a warning on this module's logger (the CLI shows it as one line)
        and one JSON line ``{"event": kind, ...}``."""
        s = self.service
        if self.status is not None:
            self.status.end()
        log.warning("%s %s: %s", s.state.name, kind, detail)
        if self._file is not None:
            record = {
                "event": kind,
                "time": time.time(),
                "state": s.state.name,
                "faults": s.faults,
                "detail": detail,
                "epochs": self.epochs,
                "frames": s.rx.summary(),
            }
            link = self.link()
            if link is not None:
                record["link"] = link
            self._file.write(json.dumps(record) + "\n")
            self._file.flush()

    def show_status(self, r: EpochResult) -> None:
        """Epoch ``r`` on the status line (when there is one)."""
        if self.status is None:
            return
        est, sig = angles_arcsec(r.est_body_rad), angles_arcsec(r.sigma_body_rad)
        if est is None or sig is None:  # (every closed epoch has both)
            return
        rx = self.service.rx
        total = f"/{self.total_s:g}" if self.total_s else ""
        self.status.show(
            f"[filter] epoch {r.epoch:5d} t={r.t_s:7.1f}{total} s {r.state.name:9s} beta {est['beta']:10.2f} "
            f"+-{sig['beta']:6.2f}  gamma {est['gamma']:10.2f} +-{sig['gamma']:6.2f} arcsec  "
            f"{frames_text(r.feed, rx.total, rx.rejected)}{loss_text(r.feed)}   "
        )

    def close(self) -> None:
        """End every output (idempotent): the file closed, rerun flushed and its server ended, the
        monitor's port freed."""
        if self.status is not None:
            self.status.end()
        if self._file is not None:
            self._file.close()
        try:
            if self.rerun is not None:
                self.rerun.close()
                self.rerun = None
        finally:
            if self.monitor is not None:
                self.monitor.close()
                self.monitor = None
