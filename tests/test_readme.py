"""The docs' layout and data flow match the code (every module they name exists, every module is named)
and the README's worked example runs as written."""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import pytest
from timing import wall_s

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("protocol", "filter_service", "emulator", "tools")


def test_every_module_is_in_the_layout_and_every_named_one_exists() -> None:
    layout = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    named = set(re.findall(r"([a-z0-9_]+\.py)\b", layout))
    modules = {p.name for f in FOLDERS for p in (ROOT / f).rglob("*.py") if p.name != "__init__.py"}
    commands = {p.name for p in (ROOT / "tools" / "commands").glob("*.py")}
    missing = sorted(modules - named - commands)  # (the commands: one per subcommand, named as a folder)
    assert not missing, f"docs/architecture.md does not name {missing}"
    tests_named = {n for n in named if (ROOT / "tests" / n).exists()}
    unknown = sorted(named - modules - tests_named - {"__init__.py"})
    assert not unknown, f"docs/architecture.md names modules that do not exist: {unknown}"
    flow = layout[layout.index("How a frame becomes an estimate") :]
    for path in re.findall(r"((?:[a-z0-9_]+/)+[a-z0-9_]+\.py)", flow):
        assert (ROOT / path).exists(), path


def test_the_frames_path_names_what_its_modules_define() -> None:
    """The path in docs/architecture.md is drawn from the code: each ``Name (module)`` or
    ``Name.method (module)`` it gives is a class, function or method defined in that module."""
    layout = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    flow = layout[layout.index("How a frame becomes an estimate") :]
    flow = flow[flow.index("```") : flow.index("```", flow.index("```") + 3)]
    pairs = re.findall(
        r"\b([A-Za-z_][A-Za-z0-9_]*(?:\.[a-z_][a-z0-9_]*)?)[\s,(]+((?:[a-z0-9_]+/)+[a-z0-9_]+\.py)", flow
    )
    assert len(pairs) >= 20, pairs  # (the path names some twenty steps)
    for name, path in pairs:
        source = (ROOT / path).read_text(encoding="utf-8")
        owner, _, method = name.partition(".")
        assert re.search(rf"^(class|def) {owner}\b", source, re.M), f"{path} defines no {owner} (docs/architecture.md)"
        if method:
            body = source[re.search(rf"^class {owner}\b", source, re.M).start() :]  # type: ignore[union-attr]
            nxt = re.search(r"^class ", body[1:], re.M)
            body = body if nxt is None else body[: nxt.start() + 1]
            assert re.search(rf"^    def {method}\b", body, re.M), f"{owner} in {path} has no {method}"


def _worked_example() -> list[list[str]]:
    """The README's worked example: the commands of the fenced block after its marker, in order."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme[readme.index("<!-- runnable: terminals") :]
    block = block[block.index("```sh") + len("```sh") : block.index("```", block.index("```sh") + 5)]
    return [shlex.split(line.split("#")[0]) for line in block.strip().splitlines() if line.strip()]


@pytest.mark.slow  # over 8 s: make test-slow (make test stays under its 5 min)
def test_the_readmes_worked_example_runs_as_written(tmp_path: Path) -> None:
    """Its three commands as they stand (the emulator's run shortened to 5 s, the names under the test's
    folder): the service waits for START, sdins control sends it on the tap, the run ends with the
    emulator's end of stream, every epoch after START written, status 0 for all three."""
    emu_cmd, filt_cmd, ctl_cmd = _worked_example()
    assert emu_cmd[:2] == [".venv/bin/sdins", "emulate"] and filt_cmd[1] == "filter" and ctl_cmd[1] == "control"
    link = str(tmp_path / "imu")

    def local(cmd: list[str]) -> list[str]:  # this interpreter's sdins; the link and files under tmp_path
        out = [sys.executable, "-m", "sdins.tools.cli", *cmd[1:]]
        out = [a.replace("/tmp/sdins-imu", link).replace("erect.jsonl", str(tmp_path / "erect.jsonl")) for a in out]
        if "--duration" in out:
            out[out.index("--duration") + 1] = "5"
        return out

    emu = subprocess.Popen(local(emu_cmd), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    filt = None
    try:
        assert emu.stdout is not None and emu.stdout.readline().startswith("pty: ")
        assert emu.stdout.readline().strip() == f"tap: {link}.tap1"
        filt = subprocess.Popen(local(filt_cmd), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert filt.stderr is not None
        said = [filt.stderr.readline() for _ in range(3)]  # what it obeys, where it listens, what it waits for
        assert said[0].startswith("[filter] control is unauthenticated"), said
        assert said[1].startswith("[filter] listening on slcan:"), said
        assert said[2].startswith("[filter] waiting for START: an ERECT_Control frame"), said
        ctl = subprocess.run(local(ctl_cmd), cwd=ROOT, capture_output=True, text=True, timeout=wall_s(30))
        out, _ = filt.communicate(timeout=wall_s(60))
        emu.communicate(timeout=wall_s(30))
    finally:
        for p in (filt, emu):
            if p is not None and p.poll() is None:
                p.kill()
    assert ctl.returncode == 0 and "sent START" in ctl.stdout + ctl.stderr, ctl.stderr
    assert filt.returncode == 0 and emu.returncode == 0, out
    assert "ended: end_of_stream" in out, out
    epochs = [json.loads(x) for x in (tmp_path / "erect.jsonl").read_text().splitlines() if '"epoch"' in x]
    assert epochs and epochs[-1]["epoch"] == len(epochs)  # started by the control frame, then every epoch


def _path_steps(branch: str) -> list[tuple[str, str]]:
    """The ``Name`` / ``Name.method`` and module of each step of docs/architecture.md's frame path that
    a frame of ``branch`` meets, in the page's order: the steps before the sorting, those of the
    branch (``"1."`` control, ``"2."`` a feed's front end, ``"3."`` the contract's frames), and
    those every sample meets after it."""
    layout = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    flow = layout[layout.index("How a frame becomes an estimate") :]
    flow = flow[flow.index("```") : flow.index("```", flow.index("```") + 3)]
    head, rest = flow.split("\n  1. ", 1)
    branches = dict(
        zip(("1.", "2.", "3."), re.split(r"\n  [23]\. ", rest.split("\n  -> every Sample", 1)[0]), strict=True)
    )
    tail = rest.split("\n  -> every Sample", 1)[1]
    text = head + branches[branch] + tail
    return re.findall(r"\b([A-Za-z_][A-Za-z0-9_]*(?:\.[a-z_][a-z0-9_]*)?)[\s,(]+((?:[a-z0-9_]+/)+[a-z0-9_]+\.py)", text)


@pytest.mark.parametrize(("branch", "feed"), [("2.", "j1939"), ("3.", None)])
def test_the_frames_path_is_in_the_order_a_frame_meets_the_code(branch: str, feed: str | None) -> None:
    """The path run, not only named: a frame that closes an epoch (the 15th, after a feed's coarse
    window) of a J1939 feed (branch 2) and of the contract's own (branch 3), traced through
    ``ErectionService.handle`` and the outputs with ``sys.setprofile``: the steps of the page on its
    branch that it calls are first called in the page's order (a step met before the one the page
    puts ahead of it fails, naming both), and most of them are met."""
    from sdins.emulator.frames import FrameSource
    from sdins.emulator.scenario import load_scenario
    from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
    from sdins.filter_service.outputs import Outputs
    from sdins.filter_service.service import ErectionService
    from sdins.protocol.feeds import load_profile

    sc = load_scenario("pad-default")
    if feed is not None:
        p = load_profile(feed)
        service = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
        sc = sc.at_rate(1.0 / p.period_s)
    else:
        p, service = None, ErectionService()
    outputs = Outputs(service)  # (the sink: no bus, no file; the estimate still goes to it at once)
    source = FrameSource(sc, service.codec, 7, feed=p)
    first: dict[tuple[str, str], int] = {}

    def profile(frame: Any, event: str, arg: object) -> None:
        if event == "call":
            code = frame.f_code
            first.setdefault(
                (code.co_filename.replace("\\", "/").rsplit("/sdins/", 1)[-1], code.co_qualname), len(first)
            )

    closed = 0
    try:
        for fr in source.next(round(30.0 * sc.rate_hz)):
            msg = can.Message(arbitration_id=fr.arbitration_id, data=fr.data, is_extended_id=fr.extended,
                              timestamp=(fr.k + 1) * sc.period_s)  # fmt: skip
            trace = closed == 14  # (after the 14th epoch: the 15th closes on one of the frames to come)
            if trace:
                first.clear()  # (the trace is of the closing frame only)
                sys.setprofile(profile)
            try:
                results = service.handle(msg)  # (the outputs are the service's sinks: run inside)
            finally:
                sys.setprofile(None)
            closed += len(results)
            if trace and results:
                break
    finally:
        outputs.close()
    assert closed == 15, f"the run closed {closed} epochs, not the 15 the trace is of"

    def first_call(name: str, path: str) -> int | None:
        owner, _, method = name.partition(".")
        hits = [i for (file, qual), i in first.items() if file == path
                and (qual == name if method else qual == owner or qual.startswith(owner + "."))]  # fmt: skip
        return min(hits, default=None)

    def is_value(name: str, path: str) -> bool:  # (a dataclass's or a tuple's making is no call the profiler sees)
        obj = getattr(importlib.import_module("sdins." + path[:-3].replace("/", ".")), name.partition(".")[0], None)
        return isinstance(obj, type) and (dataclasses.is_dataclass(obj) or issubclass(obj, tuple))

    steps = [(name, path) for name, path in _path_steps(branch) if not is_value(name, path)]
    met = [(name, path, i) for name, path in steps if (i := first_call(name, path)) is not None]
    for (a, pa, ia), (b, pb, ib) in itertools.pairwise(met):
        assert ia < ib, f"docs/architecture.md puts {a} ({pa}) before {b} ({pb}), but a frame meets {b} first"
    assert len(met) >= 12, f"the closing frame met only {[m[0] for m in met]} of the page's steps"
