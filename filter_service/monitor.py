"""Watching a run from another machine's tools: a Prometheus exposition (``/metrics``) and one JSON
object (``/status``), served over HTTP on loopback unless the user names another address.

:class:`MonitorServer` is the HTTP side (``/metrics``, ``/status``, ``/``), :class:`ServiceMonitor` the
erection service's metrics (fed the JSON line of each epoch, so ``/metrics`` and ``/status`` say what
the JSON lines say), :class:`CampaignMonitor` a campaign's progress. The addresses are parsed and
checked by :func:`parse_listen` (a host that is not loopback needs ``allow_remote``) and
:func:`check_port_free` (a port in use is one clear error before anything starts).
"""

from __future__ import annotations

import errno
import ipaddress
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from sdins.protocol.json_types import JsonObject

from .exposition import epoch_families

log = logging.getLogger(__name__)

LOOPBACK_HOST = "127.0.0.1"
REMOTE_OPTION = "--allow-remote"
# the epoch latency's buckets, s: from the SLCAN link's sub-millisecond path to a stalled host
LATENCY_BUCKETS_S = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)


@dataclass(frozen=True)
class Listen:
    """Where a server listens: ``host`` (an IP address or ``localhost``) and ``port`` (0: any free one)."""

    host: str
    port: int

    def url(self, port: int | None = None) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port if port is None else port}"


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_listen(text: str, option: str, *, allow_remote: bool = False, default_port: int | None = None) -> Listen:
    """``PORT``, ``HOST:PORT`` or ``[V6]:PORT`` as a :class:`Listen` (the host defaults to 127.0.0.1).

    Raises
    ------
    ValueError
        A port that is not 0-65535, a host that is not an IP address (or ``localhost``), or a host that
        is not loopback without ``allow_remote`` (the user's explicit ``--allow-remote``).
    """
    text = text.strip()
    host, port_text = LOOPBACK_HOST, text
    if text.startswith("["):
        inner, sep, rest = text[1:].partition("]")
        if not sep or not rest.startswith(":"):
            raise ValueError(f"{option} {text}: expected [IPV6]:PORT")
        host, port_text = inner, rest[1:]
    elif ":" in text:
        host, _, port_text = text.rpartition(":")
    if not port_text and default_port is not None:
        port_text = str(default_port)
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{option} {text}: expected [HOST:]PORT, got port {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{option} {text}: the port must be 0-65535, got {port}")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ValueError(f"{option} {text}: the host must be an IP address or localhost, got {host!r}") from None
    if not is_loopback(host) and not allow_remote:
        raise ValueError(
            f"{option} {text}: {host} is not a loopback address; other machines could reach it "
            f"(add {REMOTE_OPTION} to serve them)"
        )
    return Listen(host, port)


def warn_if_remote(listen: Listen, what: str) -> None:
    """One warning when a server listens where other machines can reach it (the user asked for it)."""
    if not is_loopback(listen.host):
        log.warning("%s listens on %s: reachable from other machines, with no authentication", what, listen.host)


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _bind_error(exc: OSError, listen: Listen, option: str) -> ValueError:
    """The one line for an address that cannot be bound."""
    why = "in use" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
    return ValueError(f"{option}: cannot listen on {listen.host}:{listen.port}: the port is {why}")


def check_port_free(listen: Listen, option: str) -> None:
    """Raise ``ValueError`` (one line) when ``listen``'s port cannot be bound (in use, or not allowed)."""
    if listen.port == 0:
        return
    with socket.socket(_family(listen.host), socket.SOCK_STREAM) as s:
        # as the servers bind (http.server and rerun both set it): a port whose last run's connections
        # linger in TIME_WAIT is free, one with a listener is not
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((listen.host, listen.port))
        except OSError as exc:
            raise _bind_error(exc, listen, option) from None


def free_port(host: str = LOOPBACK_HOST, *, udp: bool = False) -> int:
    """A port the OS says is free on ``host`` now (a child server's second port; with ``udp``, a
    datagram port: a serial run's truth side channel)."""
    with socket.socket(_family(host), socket.SOCK_DGRAM if udp else socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class MonitorServer:
    """``/metrics`` (Prometheus text exposition), ``/status`` (one JSON object) and ``/`` (an index),
    served by a thread until :meth:`close`.

    Parameters
    ----------
    listen : Listen
    registry : prometheus_client.CollectorRegistry
    status : callable
        The ``/status`` object now, or None before there is one (then 503 with a reason).
    option : str
        The option that asked for it, for the error text.

    Raises
    ------
    ValueError
        The address cannot be bound (a port in use): one line.
    """

    def __init__(
        self, listen: Listen, registry: Any, status: Callable[[], dict[str, Any] | None], option: str = "--metrics"
    ) -> None:
        from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

        def body(path: str) -> tuple[int, str, bytes]:
            if path == "/metrics":
                return 200, CONTENT_TYPE_LATEST, generate_latest(registry)
            if path == "/status":
                obj = status()
                if obj is None:
                    return 503, "application/json", b'{"error": "no epoch has closed yet"}\n'
                return 200, "application/json", (json.dumps(obj) + "\n").encode()
            if path == "/":
                return 200, "text/plain; charset=utf-8", b"sdins: /metrics (Prometheus), /status (JSON)\n"
            return 404, "text/plain; charset=utf-8", f"not found: {path} (try /metrics or /status)\n".encode()

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                try:
                    code, ctype, data = body(self.path.split("?", 1)[0])
                except Exception as exc:  # a failing collector answers 500, never ends the run
                    log.warning("monitor: %s failed: %s", self.path, exc)
                    code, ctype, data = 500, "text/plain; charset=utf-8", f"{exc}\n".encode()
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, format: str, *args: Any) -> None:
                log.debug("monitor: " + format, *args)

        class Server(ThreadingHTTPServer):
            address_family = _family(listen.host)
            daemon_threads = True

        try:
            self._httpd = Server((listen.host, listen.port), Handler)
        except OSError as exc:
            raise _bind_error(exc, listen, option) from None
        self.port = int(self._httpd.server_address[1])
        self.listen = Listen(listen.host, self.port)
        self.url = self.listen.url()
        warn_if_remote(listen, f"{option} {self.url}")
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="sdins-monitor", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop serving and free the port (idempotent)."""
        if self._thread.is_alive():
            self._httpd.shutdown()
            self._thread.join()
        self._httpd.server_close()


class ServiceMonitor:
    """The erection service's ``/metrics`` and ``/status``: each epoch's JSON line goes in
    (:meth:`epoch`), and the epoch latency (:meth:`latency`) into a histogram.

    ``/status`` is the last epoch's JSON line, as the ``--out`` file has it; the metrics are that line's
    numbers (cumulative counts as counters), the faults raised counted by reason over the run, and the
    latency from each epoch's closing sample's arrival to its estimate sent.
    """

    def __init__(self, listen: Listen, option: str = "--metrics") -> None:
        from prometheus_client import CollectorRegistry, Histogram

        self.registry = CollectorRegistry(auto_describe=True)
        self._lock = threading.Lock()
        self._last: dict[str, Any] | None = None
        self._epochs = 0
        self._raised: dict[str, int] = {}
        self._active: set[str] = set()
        monitor = self

        class Collector:
            def collect(self) -> Iterator[Any]:
                with monitor._lock:
                    record, n, raised = monitor._last, monitor._epochs, dict(monitor._raised)
                if record is not None:
                    yield from epoch_families(record, n, raised)

        self.registry.register(Collector())
        self.latency_s = Histogram(
            "sdins_epoch_latency_seconds",
            "From the arrival of an epoch's closing sample to its ERECT_Estimate sent, s",
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.server = MonitorServer(listen, self.registry, self.status, option)
        self.url = self.server.url

    def epoch(self, record: JsonObject) -> None:
        """One epoch's JSON line (the object written to ``--out``)."""
        faults = record.get("faults") or ()
        now = {str(f) for f in faults} if isinstance(faults, list) else set()
        with self._lock:
            for reason in now - self._active:
                self._raised[reason] = self._raised.get(reason, 0) + 1
            self._active = now
            self._last = record
            self._epochs += 1

    def latency(self, seconds: float) -> None:
        self.latency_s.observe(seconds)

    def status(self) -> JsonObject | None:
        with self._lock:
            return self._last

    def close(self) -> None:
        self.server.close()


class CampaignMonitor:
    """A campaign's progress on ``/metrics`` and ``/status``: chunks done of all, run-epochs done and
    their rate, and the time left at that rate."""

    def __init__(self, listen: Listen, option: str = "--metrics") -> None:
        from prometheus_client import CollectorRegistry, Counter, Gauge

        self.registry = CollectorRegistry(auto_describe=True)
        self._lock = threading.Lock()
        self.chunks_total = Gauge("sdins_campaign_chunks", "The campaign's chunks", registry=self.registry)
        self.chunks_done = Counter(
            "sdins_campaign_chunks_done", "Chunks done (with those kept from before)", registry=self.registry
        )
        self.run_epochs = Counter(
            "sdins_campaign_run_epochs_done", "Run-epochs computed by this call", registry=self.registry
        )
        self.rate = Gauge("sdins_campaign_run_epochs_per_second", "Run-epochs a second so far", registry=self.registry)
        self.eta = Gauge(
            "sdins_campaign_eta_seconds", "Time left at that rate, s (-1: not known yet)", registry=self.registry
        )
        self._state: dict[str, Any] = {"chunks_total": 0, "chunks_done": 0, "run_epochs_done": 0, "run_epochs_left": 0}
        self._started = time.monotonic()
        self.eta.set(-1)
        self.server = MonitorServer(listen, self.registry, self.status, option)
        self.url = self.server.url

    def start(self, chunks_total: int, chunks_done: int, run_epochs_left: int) -> None:
        with self._lock:
            self._started = time.monotonic()
            self.chunks_total.set(chunks_total)
            self.chunks_done.inc(chunks_done)
            self._state.update(chunks_total=chunks_total, chunks_done=chunks_done, run_epochs_left=run_epochs_left)

    def chunk_done(self, run_epochs: int) -> None:
        with self._lock:
            s = self._state
            s["chunks_done"] += 1
            s["run_epochs_done"] += run_epochs
            s["run_epochs_left"] = max(0, s["run_epochs_left"] - run_epochs)
            self.chunks_done.inc()
            self.run_epochs.inc(run_epochs)
            elapsed = max(time.monotonic() - self._started, 1e-9)
            rate = s["run_epochs_done"] / elapsed
            self.rate.set(rate)
            self.eta.set(s["run_epochs_left"] / rate if rate > 0 else -1)

    def status(self) -> JsonObject:
        with self._lock:
            s = dict(self._state)
        elapsed = time.monotonic() - self._started
        rate = s["run_epochs_done"] / elapsed if elapsed > 0 else 0.0
        s.update(
            elapsed_s=elapsed,
            run_epochs_per_second=rate,
            eta_s=(s["run_epochs_left"] / rate) if rate > 0 else None,
        )
        return s

    def close(self) -> None:
        self.server.close()
