"""Watching a run (docs/watch.md): rerun's web viewer in a real browser, ``/metrics`` and ``/status``
against the JSON lines of the same run, a campaign's progress, and the servers' addresses and ends."""

from __future__ import annotations

import importlib.util
import json
import logging
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from netutil import listeners
from timing import wait_until, wall_s

from sdins.filter_service.monitor import (
    CampaignMonitor,
    Listen,
    MonitorServer,
    ServiceMonitor,
    check_port_free,
    parse_listen,
)
from sdins.tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "sdins.tools.cli"]
BROWSER = Path("/usr/bin/chromium-headless-shell")  # Debian's package, which `make browser` installs
# the flags a browser needs on a machine with no network and no GPU: no sandbox (root), no calls home
BROWSER_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# the blueprint's ten plots against the empty viewer's welcome page: about 9 % of a mostly white window
# changes (the lines, axes and legends; measured here), the empty page against itself or another load of it: 0
DRAWN_FRACTION = 0.03
URL_RE = re.compile(r"(http://\S+)")
# the viewer's console lines that tell how far it came towards reading a stream (a failure's text)
VIEWER_SAYS = re.compile(r"Wasm loaded|App started|Opening URL|gRPC|log receiver|Upgrading|panic|ERROR")


def _get(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=wall_s(5)) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


def _samples(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """The exposition's samples by (name, labels), parsed by prometheus-client's own text parser."""
    from prometheus_client.parser import text_string_to_metric_families

    out = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def _epoch_lines(path: Path) -> list[dict[str, Any]]:
    return [r for r in map(json.loads, path.read_text().splitlines()) if "event" not in r]


def _pty_emulator(duration_s: float, speed: float) -> tuple[subprocess.Popen[str], str]:
    emu = subprocess.Popen(
        [*CLI, "emulate", "--bus", "pty", "--duration", str(duration_s), "--speed", str(speed), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert emu.stdout is not None
    line = emu.stdout.readline()
    assert line.startswith("pty: "), line + (emu.stderr.read() if emu.stderr else "")
    return emu, line.split()[1]


def _read_urls(proc: subprocess.Popen[str], want: tuple[str, ...]) -> dict[str, str]:
    """The URLs the service prints on stderr, one line each, before its first epoch."""
    assert proc.stderr is not None
    urls: dict[str, str] = {}
    seen = []
    while len(urls) < len(want):
        line = proc.stderr.readline()
        if not line:
            raise AssertionError(f"the service ended before printing {want}: {''.join(seen)}")
        seen.append(line)
        for key in want:
            if line.startswith(f"[filter] {key}"):
                urls[key] = URL_RE.search(line).group(1)  # type: ignore[union-attr]
    return urls


def _port(url: str) -> int:
    return int(re.match(r"http://[^/]*:(\d+)", url).group(1))  # type: ignore[union-attr]


def _grpc_port(viewer_url: str) -> int:
    return int(re.search(r"%3A(\d+)%2Fproxy", viewer_url).group(1))  # type: ignore[union-attr]


def _rerun_processes(port: int) -> list[str]:
    """The rerun servers still running with ``--port PORT`` (pgrep's status 1: none)."""
    r = subprocess.run(["pgrep", "-f", f"rerun --bind 127.0.0.1 --port {port}"], capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr  # (2 or 3 would be pgrep's own error)
    return r.stdout.split()


# -- addresses --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "remote", "expected"),
    [
        ("9100", False, Listen("127.0.0.1", 9100)),
        ("localhost:0", False, Listen("localhost", 0)),
        ("127.0.0.2:9100", False, Listen("127.0.0.2", 9100)),
        ("[::1]:9100", False, Listen("::1", 9100)),
        ("0.0.0.0:9100", True, Listen("0.0.0.0", 9100)),
        ("0.0.0.0:9100", False, "not a loopback address"),
        ("192.168.1.4:9100", False, "add --allow-remote"),
        ("70000", False, "0-65535"),
        ("pad-host:9100", False, "an IP address or localhost"),
        ("x", False, "expected [HOST:]PORT"),
        ("[::1]9100", False, "expected [IPV6]:PORT"),
    ],
)
def test_an_address_is_loopback_unless_the_user_allows_another(text: str, remote: bool, expected: Any) -> None:
    if isinstance(expected, Listen):
        assert parse_listen(text, "--metrics", allow_remote=remote) == expected
    else:
        with pytest.raises(ValueError, match=re.escape(expected)):
            parse_listen(text, "--metrics", allow_remote=remote)


def test_another_address_is_served_when_allowed_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    from prometheus_client import CollectorRegistry

    with caplog.at_level(logging.WARNING, logger="sdins.filter_service.monitor"):
        server = MonitorServer(parse_listen("0.0.0.0:0", "--metrics", allow_remote=True), CollectorRegistry(), dict)
    try:
        assert listeners(server.port) == {"0.0.0.0"}
        assert "reachable from other machines" in caplog.text
        assert _get(f"http://127.0.0.1:{server.port}/status") == (200, "{}\n")
        code, text = _get(f"http://127.0.0.1:{server.port}/nope")
        assert code == 404 and "try /metrics" in text
    finally:
        server.close()
    assert listeners(server.port) == set()


def test_the_same_port_is_free_again_right_after_a_run_that_was_scraped() -> None:
    """A restart on the same --metrics port at once: the ended server's connections linger in
    TIME_WAIT, which a port in use must not be mistaken for (SO_REUSEADDR, as the servers bind)."""
    from prometheus_client import CollectorRegistry

    first = MonitorServer(Listen("127.0.0.1", 0), CollectorRegistry(), dict)
    port = first.port
    for _ in range(3):
        assert _get(f"{first.url}/status")[0] == 200
    first.close()
    check_port_free(Listen("127.0.0.1", port), "--metrics")
    again = MonitorServer(Listen("127.0.0.1", port), CollectorRegistry(), dict)
    again.close()


@pytest.fixture
def busy_port() -> Any:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["filter", "--bus", "virtual:w", "--metrics", "{busy}"],
            "--metrics: cannot listen on 127.0.0.1:{busy}: the port is in use",
        ),
        (
            ["filter", "--bus", "virtual:w", "--rerun", "web:{busy}"],
            "--rerun web:{busy}: cannot listen on 127.0.0.1:{busy}: the port is in use",
        ),
        (["filter", "--bus", "virtual:w", "--metrics", "0.0.0.0:9100"], "0.0.0.0 is not a loopback address"),
        (["filter", "--bus", "virtual:w", "--rerun", "web:10.0.0.1:9090"], "add --allow-remote"),
        (["filter", "--bus", "virtual:w", "--rerun", "web", "--rerun", "serve"], "only one rerun server"),
        (["demo", "--web", "{busy}", "--out", "{tmp}/d"], "--web: cannot listen on 127.0.0.1:{busy}"),
        (["demo", "--metrics", "0.0.0.0:9100", "--out", "{tmp}/d"], "add --allow-remote"),
        (["campaign", "{tmp}/c.toml", "--out", "{tmp}/c", "--metrics", "{busy}"], "the port is in use"),
    ],
)
def test_a_port_in_use_or_a_host_not_allowed_is_one_line_and_status_2(
    argv: list[str], expected: str, busy_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "c.toml").write_text("[campaign]\nruns = 10\nduration_s = 5\nseed = 1\n", encoding="utf-8")
    fill = {"busy": str(busy_port), "tmp": str(tmp_path)}
    rc = main([a.format(**fill) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and expected.format(**fill) in lines[0], err
    assert not (tmp_path / "d").exists() and not (tmp_path / "c").exists()  # refused before any file


# -- /metrics and /status ---------------------------------------------------------------------------
def test_faults_are_counted_by_reason_each_time_they_are_raised() -> None:
    records = []
    for k, faults in enumerate([[], ["nis"], ["nis"], [], ["nis", "stale_input"], ["stale_input"], []]):
        records.append(
            {
                "epoch": k + 1,
                "t_s": float(k + 1),
                "state": "FAULT" if faults else "ALIGNING",
                "est_arcsec": {"alpha": 0.0, "beta": 1.0, "gamma": 2.0},
                "sigma_arcsec": {"alpha": 3.0, "beta": 4.0, "gamma": 5.0},
                "truth_arcsec": None,
                "nis": None,
                "frames": {"OK": 10 * (k + 1)},
                "faults": faults,
                "imputed": {"dv": 0, "dtheta": 0, "lost_samples": k},
            }
        )
    m = ServiceMonitor(Listen("127.0.0.1", 0))
    try:
        for i, r in enumerate(records):
            m.epoch(r)
            if i == 4:
                mid = _samples(_get(f"{m.url}/metrics")[1])
        s = _samples(_get(f"{m.url}/metrics")[1])
    finally:
        m.close()
    assert mid[("sdins_faults_total", (("reason", "nis"),))] == 2  # raised at epochs 2 and 5
    assert mid[("sdins_fault_active", (("reason", "stale_input"),))] == 1
    assert s[("sdins_faults_total", (("reason", "nis"),))] == 2
    assert s[("sdins_faults_total", (("reason", "stale_input"),))] == 1  # held over epochs 5-6: once
    assert s[("sdins_fault_active", (("reason", "nis"),))] == 0
    assert s[("sdins_epochs_total", ())] == len(records)
    assert s[("sdins_state", (("state", "ALIGNING"),))] == 1 and s[("sdins_state", (("state", "FAULT"),))] == 0
    assert s[("sdins_imputed_total", (("kind", "lost_samples"),))] == 6
    assert ("sdins_nis", ()) not in s  # no update: no NIS sample rather than a made-up one


def test_metrics_and_status_say_what_the_json_lines_of_the_same_run_say(tmp_path: Path) -> None:
    """A live run over the pty SLCAN link: /metrics (parsed by prometheus-client) and /status scraped
    while it erects, then checked against the JSON line of the same epoch in --out."""
    emu, pty = _pty_emulator(duration_s=30, speed=10)
    out = tmp_path / "f.jsonl"
    svc = subprocess.Popen(
        [*CLI, "filter", "--bus", f"slcan:{pty}", "--out", str(out), "--metrics", "0", "--idle-exit", "3", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        base = _read_urls(svc, ("metrics:",))["metrics:"].removesuffix("/metrics")
        wait_until(
            lambda: _get(f"{base}/status")[0] == 200 and json.loads(_get(f"{base}/status")[1])["epoch"] >= 5,
            "an epoch 5 on /status",
            30.0,
            poll_s=0.05,
        )
        for _ in range(20):  # an epoch may close between two requests: the same epoch before and after
            before = _samples(_get(f"{base}/metrics")[1])
            status = json.loads(_get(f"{base}/status")[1])
            after = _samples(_get(f"{base}/metrics")[1])
            if before[("sdins_epoch", ())] == after[("sdins_epoch", ())] == status["epoch"]:
                break
        else:
            raise AssertionError("no quiet moment between epochs in 20 tries")
        svc.communicate(timeout=wall_s(30))
        emu.communicate(timeout=wall_s(10))
    finally:
        for p in (svc, emu):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert svc.returncode == 0
    lines = _epoch_lines(out)
    k = next(i for i, r in enumerate(lines) if r["epoch"] == status["epoch"])
    assert status == lines[k]  # /status is that epoch's JSON line, to the bit
    m = after
    assert m[("sdins_epochs_total", ())] == k + 1
    assert m[("sdins_time_seconds", ())] == lines[k]["t_s"]
    for cls, n in lines[k]["frames"].items():
        assert m[("sdins_frames_total", (("class", cls),))] == n, cls
    assert lines[k]["frames"]["OK"] > 0
    for key in ("frames", "acks", "noise_lines", "noise_bytes"):
        assert m[(f"sdins_link_{key}_total", ())] == lines[k]["link"][key], key
    for angle in ("alpha", "beta", "gamma"):
        assert m[("sdins_estimate_arcsec", (("angle", angle),))] == lines[k]["est_arcsec"][angle], angle
        assert m[("sdins_sigma_arcsec", (("angle", angle),))] == lines[k]["sigma_arcsec"][angle], angle
    assert m[("sdins_state", (("state", lines[k]["state"]),))] == 1
    # every epoch sent its estimate on the bus, each observed once; the latencies are a host's (<= 5 s)
    assert m[("sdins_epoch_latency_seconds_count", ())] == k + 1
    assert 0 < m[("sdins_epoch_latency_seconds_sum", ())] / (k + 1) < 5.0
    assert m[("sdins_epoch_latency_seconds_bucket", (("le", "+Inf"),))] == k + 1


def test_a_campaigns_progress_is_served_while_it_runs(tmp_path: Path) -> None:
    from sdins.tools.campaign import Spec, run_campaign
    from sdins.tools.campaign.chunks import plan

    spec = Spec.from_mapping({"campaign": {"runs": 90, "duration_s": 10, "seed": 3, "chunk_runs": 30}})
    tasks = plan(spec)
    m = CampaignMonitor(Listen("127.0.0.1", 0))
    seen: list[dict[str, Any]] = []
    real = m.chunk_done

    def chunk_done(run_epochs: int) -> None:  # what a dashboard polling /status sees after each chunk
        real(run_epochs)
        seen.append(json.loads(_get(f"{m.url}/status")[1]))

    m.chunk_done = chunk_done  # type: ignore[method-assign]
    try:
        run_campaign(spec, tmp_path / "c", workers=0, progress=False, monitor=m)
        s = _samples(_get(f"{m.url}/metrics")[1])
    finally:
        m.close()
    total = sum(t.run_epochs for t in tasks)
    assert len(tasks) == 3 and [x["chunks_done"] for x in seen] == [1, 2, 3]
    assert [x["run_epochs_left"] for x in seen] == [total - sum(t.run_epochs for t in tasks[: i + 1]) for i in range(3)]
    assert seen[0]["eta_s"] > 0 and seen[-1]["eta_s"] == 0
    assert s[("sdins_campaign_chunks", ())] == 3 and s[("sdins_campaign_chunks_done_total", ())] == 3
    assert s[("sdins_campaign_run_epochs_done_total", ())] == total
    assert s[("sdins_campaign_run_epochs_per_second", ())] > 0 and s[("sdins_campaign_eta_seconds", ())] == 0


# -- the servers end with the run -------------------------------------------------------------------
@pytest.mark.parametrize("end", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "sigkill"])
def test_the_servers_are_gone_when_the_run_is_interrupted_or_killed(end: signal.Signals, tmp_path: Path) -> None:
    """Ctrl-C: the service ends its rerun server and its monitor (status 130). SIGKILL, which no code
    sees: the rerun server, the service's child, ends with it all the same (PR_SET_PDEATHSIG)."""
    emu, pty = _pty_emulator(duration_s=600, speed=1)
    svc = subprocess.Popen(
        [*CLI, "filter", "--bus", f"slcan:{pty}", "--rerun", "web:0", "--metrics", "0", "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        urls = _read_urls(svc, ("rerun web viewer:", "metrics:"))
        ports = [_port(urls["rerun web viewer:"]), _grpc_port(urls["rerun web viewer:"]), _port(urls["metrics:"])]
        for port in ports:
            assert listeners(port) == {"127.0.0.1"}, port
        assert _rerun_processes(ports[1])
        svc.send_signal(end)
        svc.wait(timeout=wall_s(15))
    finally:
        for p in (svc, emu):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert svc.returncode == (130 if end == signal.SIGINT else -signal.SIGKILL)
    wait_until(lambda: not any(listeners(p) for p in ports), f"ports {ports} free", 10.0, poll_s=0.05)
    wait_until(lambda: not _rerun_processes(ports[1]), "no rerun server left", 10.0, poll_s=0.05)


# -- the web viewer in a real browser ---------------------------------------------------------------
def _changed_fraction(a: Path, b: Path) -> float:
    """The fraction of pixels that differ between two screenshots of the same size."""
    import matplotlib.image

    x, y = matplotlib.image.imread(a), matplotlib.image.imread(b)
    assert x.shape == y.shape, (x.shape, y.shape)
    return float(np.mean(np.any(np.abs(x - y) > 0.02, axis=-1)))  # 0.02: above PNG rounding, below a line


class _Writes:
    """A standard output that keeps each ``write`` call apart (what another thread's text could fall between)."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def write(self, text: str) -> int:
        self.calls.append(text)
        return len(text)

    def flush(self) -> None:
        pass


def test_the_demo_prints_the_viewers_url_on_a_line_of_its_own(monkeypatch: pytest.MonkeyPatch) -> None:
    """The service's URL line, relayed by the demo's reader thread while its main thread prints the
    status, goes out in one write with its newline: no other text can join the URL (``print`` wrote the
    newline apart, and the main thread's ``[demo] emulator ...`` once landed after ``/proxy``, so a
    browser opened ``.../proxy[demo]``, a URL the viewer cannot open)."""
    from sdins.tools.demo_relay import Relay, say

    url = "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    service = subprocess.Popen(
        [sys.executable, "-c", f"import sys; print('[filter] rerun web viewer: {url}', file=sys.stderr)"],
        stderr=subprocess.PIPE,
        text=True,
    )
    out = _Writes()
    monkeypatch.setattr(sys, "stdout", out)
    try:
        relay = Relay(service)
        say("[demo] emulator (baseline) -> pty -> service")  # the main thread's line, at the same time
        relay.text()  # (its reader ends with the service's stderr)
    finally:
        service.wait(timeout=wall_s(10))
    shown = [c for c in out.calls if "rerun web viewer" in c]
    assert shown == [f"\n[demo] rerun web viewer: {url}\n"], out.calls
    assert all(c.endswith("\n") for c in out.calls), out.calls  # every write a whole line


@pytest.mark.skipif(
    not BROWSER.exists(), reason=f"{BROWSER} is not installed (make browser installs Debian's chromium-headless-shell)"
)
@pytest.mark.skipif(
    importlib.util.find_spec("playwright") is None, reason="playwright is not installed: pip install -e '.[dev]'"
)
def test_the_web_viewer_shows_the_live_timelines_in_a_real_browser(tmp_path: Path) -> None:
    """``sdins demo --web`` over the pty link, opened in Debian's chromium headless shell through
    Playwright: the viewer's page loads, it reads the service's gRPC stream (its request answered 200),
    and after 20 s of erection its screenshot differs from the empty viewer's. Ctrl-C then ends it, and
    its servers with it. The PNGs are kept in results/watch/ for a person to look at."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError
    from playwright.sync_api import sync_playwright

    keep = ROOT / "results" / "watch"
    keep.mkdir(parents=True, exist_ok=True)
    out = tmp_path / "demo"
    demo = subprocess.Popen(
        [*CLI, "demo", "--web", "0", "--duration", "600", "--speed", "2", "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert demo.stdout is not None
        url = None
        while url is None:
            line = demo.stdout.readline()
            assert line, f"the demo ended before printing its URL: {demo.stderr.read() if demo.stderr else ''}"
            if line.startswith("[demo] rerun web viewer:"):
                url = URL_RE.search(line).group(1)  # type: ignore[union-attr]
        grpc = _grpc_port(url)
        assert listeners(_port(url)) == {"127.0.0.1"} and listeners(grpc) == {"127.0.0.1"}
        jsonl = out / "demo.jsonl"

        def pad_time() -> float:
            rows = (
                [r for r in map(json.loads, jsonl.read_text().splitlines()[:-1]) if "t_s" in r]
                if jsonl.exists()
                else []
            )
            return rows[-1]["t_s"] if rows else 0.0

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(BROWSER), args=BROWSER_ARGS)
            try:
                size = {"width": 1600, "height": 900}
                empty = browser.new_page(viewport=size)  # the viewer with nothing to show
                empty.set_default_timeout(wall_s(30) * 1000)  # (every wait, a screenshot's too, through the slack)
                empty.goto(url.split("?", 1)[0], timeout=wall_s(30) * 1000)
                empty.wait_for_selector("canvas", timeout=wall_s(30) * 1000)
                page = browser.new_page(viewport=size)
                page.set_default_timeout(wall_s(30) * 1000)
                console: list[str] = []
                page.on("console", lambda m: console.append(m.text))
                # every request the page made, and how any failed: the failure's text
                asked: list[str] = []
                page.on("request", lambda r: asked.append(f"{time.monotonic():.1f} ask {r.url}"))
                page.on("requestfailed", lambda r: asked.append(f"{time.monotonic():.1f} failed {r.url} {r.failure}"))
                page.on("crash", lambda _: asked.append(f"{time.monotonic():.1f} the page crashed"))
                # (the sync API delivers events only inside its own calls: wait for the response in one)
                t0 = time.monotonic()
                try:
                    with page.expect_response(lambda r: f":{grpc}/" in r.url, timeout=wall_s(60) * 1000) as proxy:
                        page.goto(url, timeout=wall_s(30) * 1000)
                    answered = proxy.value.status
                except PlaywrightTimeoutError:
                    raise AssertionError(
                        f"no response from the gRPC port {grpc} {time.monotonic() - t0:.0f} s after {t0:.1f}; "
                        f"the demo {'ran' if demo.poll() is None else f'ended ({demo.returncode})'}; "
                        f"requests: {asked}; the viewer said: {[m for m in console if VIEWER_SAYS.search(m)]}"
                    ) from None
                wait_until(lambda: pad_time() >= 20.0, "20 s of erection", 30.0, poll_s=0.2)
                empty.screenshot(path=str(keep / "empty_viewer.png"))
                shot = keep / "viewer_after_20s.png"

                def timelines_drawn() -> bool:
                    page.screenshot(path=str(shot))
                    return _changed_fraction(shot, keep / "empty_viewer.png") > DRAWN_FRACTION

                wait_until(timelines_drawn, "the timelines drawn in the viewer", 60.0, poll_s=0.5)
            finally:
                browser.close()
        changed = _changed_fraction(shot, keep / "empty_viewer.png")
        demo.send_signal(signal.SIGINT)  # Ctrl-C: both processes end, the files of what ran are kept
        demo.wait(timeout=wall_s(30))
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
    assert answered == 200, (answered, console[-5:])  # the viewer reads the service's stream
    assert changed > DRAWN_FRACTION, changed
    assert demo.returncode == 130, demo.stderr.read() if demo.stderr else ""
    assert (out / "demo.rrd").stat().st_size > 0  # the recording is saved while it streams
    wait_until(lambda: not listeners(_port(url)) and not listeners(grpc), "the viewer's ports free", 10.0)
