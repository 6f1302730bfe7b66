"""Where each epoch goes, one sink each (:mod:`.sink`): the bus (:class:`CanSink`, the ERECT frames), a
JSON-lines file (:class:`JsonLinesSink`, the epochs and the events), rerun (:class:`RerunSink`), the
status line (:class:`StatusSink`) and ``/metrics`` (:class:`MonitorSink`); :class:`Outputs` is the
command line's fan-out of them, attached to the service it is made for. Every sink is given the
service's events (:mod:`.events`) in order and reads nothing back from the service."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import can

from sdins.protocol.json_types import JsonObject
from sdins.protocol.progress import Progress
from sdins.protocol.receive import rejected_of

from .events import EpochClosed, EstimateReady, Event, ServiceEvent
from .results import EpochResult, ErectFrames, angles_arcsec
from .service import ErectionService
from .sink import Sink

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


#: A link's counts for a JSON line, as of now (None: none to tell); set by the run loop that owns the link.
LinkStats = Callable[[], dict[str, Any] | None]


def _no_link() -> dict[str, Any] | None:
    return None


class CanSink:
    """The ERECT frames on the bus: ERECT_Estimate the moment the estimate is ready, the rest when the
    epoch closed (each signed after it with an output key). A send the bus refuses is counted
    (:attr:`send_failed`), never raised.

    Parameters
    ----------
    bus : can.BusABC
    frames : ErectFrames
        The encoder (the contract's codec, the alive counters, the output signer).
    """

    def __init__(self, bus: can.BusABC, frames: ErectFrames) -> None:
        self.bus = bus
        self.frames = frames
        self.send_failed = 0
        self.estimate_sent_at = 0.0  # when the last ERECT_Estimate went out (Unix time, s)
        self._estimated = -1  # the epoch whose ERECT_Estimate went out

    def _send(self, messages: list[can.Message]) -> None:
        for msg in self.frames.signed(messages):
            try:
                self.bus.send(msg, timeout=0.1)
            except can.CanError:
                self.send_failed += 1

    def on_event(self, event: Event) -> None:
        if isinstance(event, EstimateReady):
            self._send([self.frames.estimate(event.epoch, event.est_body_rad)])
            self.estimate_sent_at = time.time()
            self._estimated = event.epoch
        elif isinstance(event, EpochClosed):
            r = event.result
            sent = r.epoch == self._estimated  # (else an epoch whose estimate this sink never saw: sent whole)
            self._send(self.frames.frames(r, estimate=not sent))
            if not sent:
                self.estimate_sent_at = time.time()


class JsonLinesSink:
    """Each epoch's JSON line and each event's (``{"event": kind, ...}``), flushed as written.

    Parameters
    ----------
    path : str or Path
        Made with its folder; written over.
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[str] = path.open("w", encoding="utf-8")
        self.link: LinkStats = _no_link

    def _write(self, record: JsonObject) -> None:
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def on_event(self, event: Event) -> None:
        if isinstance(event, EpochClosed):
            self._write(event.record(self.link()))
        elif isinstance(event, ServiceEvent):
            record: JsonObject = {
                "event": event.kind,
                "time": event.time_s,
                "state": event.state.name,
                "faults": list(event.faults),
                "detail": event.detail,
                "epochs": event.epochs,
                "frames": event.frames,
            }
            if (link := self.link()) is not None:
                record["link"] = link
            self._write(record)

    def close(self) -> None:
        self._file.close()


class RerunSink:
    """Each epoch on the rerun timelines (:class:`~.rerun_log.RerunLogger`)."""

    def __init__(self, logger: RerunLogger) -> None:
        self.logger = logger

    def on_event(self, event: Event) -> None:
        if isinstance(event, EpochClosed):
            self.logger.log(event.result)

    def close(self) -> None:
        self.logger.close()


class MonitorSink:
    """Each epoch's JSON line to ``/metrics`` and ``/status`` (:class:`~.monitor.ServiceMonitor`), and,
    live, each estimate's latency from its closing sample's arrival."""

    def __init__(self, monitor: ServiceMonitor, *, live: bool = False) -> None:
        self.monitor = monitor
        self.live = live
        self.link: LinkStats = _no_link

    def on_event(self, event: Event) -> None:
        if isinstance(event, EstimateReady):
            if self.live and event.sample_time_s is not None:
                self.monitor.latency(max(0.0, time.time() - event.sample_time_s))
        elif isinstance(event, EpochClosed):
            self.monitor.epoch(event.record(self.link()))

    def close(self) -> None:
        self.monitor.close()


class StatusSink:
    """The status line: each epoch on it; an event ends it (its warning goes on a line of its own)."""

    def __init__(self, status: Progress, total_s: float | None = None) -> None:
        self.status = status
        self.total_s = total_s
        self.last: EpochResult | None = None

    def on_event(self, event: Event) -> None:
        if isinstance(event, EpochClosed):
            self.last = event.result
            self.show(event.result)
        elif isinstance(event, ServiceEvent):
            self.status.end()

    def show(self, r: EpochResult) -> None:
        """Epoch ``r`` on the status line."""
        est, sig = angles_arcsec(r.est_body_rad), angles_arcsec(r.sigma_body_rad)
        if est is None or sig is None:  # (every closed epoch has both)
            return
        total = f"/{self.total_s:g}" if self.total_s else ""
        frames = frames_text(r.feed, sum(r.frames.values()), rejected_of(r.frames))
        self.status.show(
            f"[filter] epoch {r.epoch:5d} t={r.t_s:7.1f}{total} s {r.state.name:9s} beta {est['beta']:10.2f} "
            f"+-{sig['beta']:6.2f}  gamma {est['gamma']:10.2f} +-{sig['gamma']:6.2f} arcsec  "
            f"{frames}{loss_text(r.feed)}   "
        )

    def close(self) -> None:
        self.status.end()


class Outputs:
    """The command line's outputs: the bus, a JSON-lines file, rerun, the status line and the monitor,
    each a sink, attached to ``service`` as one (its :meth:`on_event` hands each event to them in that
    order: the estimate on the bus first). Events also go to this module's logger as a warning (the
    CLI shows it as one line).

    Parameters
    ----------
    service : ErectionService
        The service whose events these are (its codec and output signer encode the frames).
    bus : can.BusABC, optional
        The ERECT frames' bus.
    out : str or Path, optional
        The JSON-lines file.
    rerun : str or sequence of str, optional
        The rerun targets (:mod:`.rerun_log`).
    status : Progress, optional
    total_s : float, optional, s
        The run's length, for the status line.
    metrics : Listen, optional
        Where ``/metrics`` listens.
    live : bool
        True on a live link: the monitor measures each estimate's latency.
    """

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
        self.epochs = 0
        self.last: EpochResult | None = None
        self.can: CanSink | None = None
        self.status: StatusSink | None = None
        self.sinks: list[Sink] = []
        self._closers: list[Callable[[], None]] = []
        self._links: list[JsonLinesSink | MonitorSink] = []
        try:  # (the servers first: a port in use is refused before any file is made)
            if bus is not None:
                self.can = CanSink(bus, ErectFrames(service.codec, signer=service.output_signer))
                self.sinks.append(self.can)
            if metrics is not None:
                from .monitor import ServiceMonitor

                self._add(MonitorSink(ServiceMonitor(metrics), live=live))
            if rerun is not None:
                from .rerun_log import DEFAULT_SERVER_MEMORY_LIMIT, RerunLogger

                limit = rerun_memory_limit or DEFAULT_SERVER_MEMORY_LIMIT
                self._add(RerunSink(RerunLogger(rerun, allow_remote=allow_remote, memory_limit=limit)))
            if out is not None:
                self._add(JsonLinesSink(out))
            if status is not None:
                self.status = StatusSink(status, total_s)
                self._add(self.status)
        except BaseException:
            self.close()
            raise
        service.attach(self)

    def _add(self, sink: JsonLinesSink | MonitorSink | RerunSink | StatusSink) -> None:
        self.sinks.append(sink)
        self._closers.append(sink.close)
        if isinstance(sink, (JsonLinesSink, MonitorSink)):
            self._links.append(sink)

    @property
    def link(self) -> LinkStats:
        """The link's counts for each JSON line (the run loop sets it to its link's)."""
        return self._links[0].link if self._links else _no_link

    @link.setter
    def link(self, stats: LinkStats) -> None:
        for sink in self._links:
            sink.link = stats

    @property
    def bus(self) -> can.BusABC | None:
        """The ERECT frames' bus (None: not on a bus)."""
        return None if self.can is None else self.can.bus

    @bus.setter
    def bus(self, bus: can.BusABC) -> None:
        """The ERECT frames' bus from now on: a link opened after the outputs were made (the frames go
        first, ahead of every other sink), or a reopened one (the encoder and alive counters kept)."""
        if self.can is None:
            self.can = CanSink(bus, ErectFrames(self.service.codec, signer=self.service.output_signer))
            self.sinks.insert(0, self.can)
        else:
            self.can.bus = bus

    @property
    def rerun(self) -> RerunLogger | None:
        """The rerun logger (None: no ``--rerun``)."""
        return next((s.logger for s in self.sinks if isinstance(s, RerunSink)), None)

    @property
    def monitor(self) -> ServiceMonitor | None:
        """The ``/metrics`` server's monitor (None: no ``--metrics``)."""
        return next((s.monitor for s in self.sinks if isinstance(s, MonitorSink)), None)

    @property
    def send_failed(self) -> int:
        """ERECT frames the bus refused."""
        return 0 if self.can is None else self.can.send_failed

    @property
    def estimate_sent_at(self) -> float:
        """When the last ERECT_Estimate went on the bus (Unix time, s; 0 before the first)."""
        return 0.0 if self.can is None else self.can.estimate_sent_at

    def on_event(self, event: Event) -> None:
        if isinstance(event, EpochClosed):
            self.epochs += 1
            self.last = event.result
        for sink in self.sinks:
            sink.on_event(event)
        if isinstance(event, ServiceEvent):  # (after the status line ended: a line of its own)
            log.warning("%s %s: %s", event.state.name, event.kind, event.detail)

    def refresh(self) -> None:
        """The last epoch on the status line again (after a warning ended it)."""
        if self.status is not None and self.last is not None:
            self.status.show(self.last)

    def close(self) -> None:
        """End every output (idempotent): detached from the service, the file closed, rerun flushed and
        its server ended, the monitor's port freed, the status line ended."""
        if self in self.service.sinks:
            self.service.detach(self)
        closers, self._closers = self._closers, []
        errors: list[BaseException] = []
        for close in reversed(closers):
            try:
                close()
            except Exception as exc:  # (each output ends whatever another's end raised)
                errors.append(exc)
        if errors:
            raise errors[0]
