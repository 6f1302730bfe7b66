"""Every fenced example in README.md and docs/*.md marked runnable runs as written (``make test-slow``).

A block marked ``<!-- runnable: terminals ... -->`` is one command a line, each in its own terminal,
started in order: the next starts once the one before is ready (it printed where it listens: an
emulator's ``pty: `` line, a service's ``listening on`` line) or has ended. Every command must end with
status 0. They run as a user runs them: from a folder that holds the project's ``examples/``, ``tests/``
and ``.venv`` (this interpreter's), with that ``.venv/bin`` first on PATH, paths as written."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import pytest
from timing import wall_s

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARK = re.compile(r"^<!-- runnable: (\w+)[^\n]*-->\n```(?:sh|bash)?\n(.*?)^```", re.M | re.S)
READY = ("pty: ", "[filter] listening on ")  # (a line that says the command listens: the next may start)
RUN_S = 150.0  # s, a block's bound on a quiet machine: the longest runs 60 s of pad time in real time
READY_S = 30.0  # s, a command's bound to say it listens


@dataclass(frozen=True)
class Block:
    doc: str
    line: int
    mode: str
    commands: list[str]


def _blocks() -> list[Block]:
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for m in MARK.finditer(text):
            lines = [x.split("  #")[0].strip() for x in m.group(2).splitlines()]
            cmds = [x for x in lines if x and not x.startswith("#")]
            out.append(Block(doc.relative_to(ROOT).as_posix(), text[: m.start()].count("\n") + 1, m.group(1), cmds))
    return out


BLOCKS = _blocks()


def test_the_docs_mark_their_runnable_examples() -> None:
    """The marker is found (a changed marker must not leave this file running nothing): the README's
    worked example and docs/feeds.md's serial runs at least."""
    where = {(b.doc, b.mode) for b in BLOCKS}
    assert ("README.md", "terminals") in where and ("docs/feeds.md", "terminals") in where, BLOCKS
    assert len(BLOCKS) >= 3 and all(b.commands for b in BLOCKS), BLOCKS


class _Terminal:
    """One command in its own process; what it prints, and whether it said it listens."""

    def __init__(self, command: str, cwd: Path, env: dict[str, str]) -> None:
        self.command = command
        self.proc = subprocess.Popen(
            shlex.split(command), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.said: list[str] = []
        self.ready = threading.Event()
        self._lock = threading.Lock()
        self._readers = [threading.Thread(target=self._read, args=(s,), daemon=True) for s in self._streams()]
        for t in self._readers:
            t.start()

    def _streams(self) -> list[object]:
        return [self.proc.stdout, self.proc.stderr]

    def _read(self, stream: object) -> None:
        for line in iter(stream.readline, ""):  # type: ignore[attr-defined]
            with self._lock:
                self.said.append(line)
            if line.startswith(READY):
                self.ready.set()
        self.ready.set()  # (ended: the next may start, this one is judged by its status)

    def text(self) -> str:
        for t in self._readers:
            t.join(timeout=wall_s(5.0))
        with self._lock:
            return "".join(self.said)[-2000:]


@pytest.mark.parametrize("block", BLOCKS, ids=[f"{b.doc}:{b.line}" for b in BLOCKS])
def test_a_runnable_example_runs_as_written(block: Block, tmp_path: Path) -> None:
    assert block.mode == "terminals", f"{block.doc}:{block.line}: unknown runnable mode {block.mode!r}"
    for name in ("examples", "tests"):
        (tmp_path / name).symlink_to(ROOT / name)
    (tmp_path / ".venv").symlink_to(Path(sys.prefix))
    env = {**os.environ, "PATH": f"{Path(sys.prefix) / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"}
    terminals: list[_Terminal] = []
    try:
        for cmd in block.commands:
            if terminals:
                before = terminals[-1]
                assert before.ready.wait(wall_s(READY_S)), f"{before.command!r} did not say it listens: {before.text()}"
            terminals.append(_Terminal(cmd, tmp_path, env))
        for t in terminals:
            try:
                t.proc.wait(timeout=wall_s(RUN_S))
            except subprocess.TimeoutExpired:
                raise AssertionError(f"{t.command!r} still running after {wall_s(RUN_S):.0f} s: {t.text()}") from None
    finally:
        for t in terminals:
            if t.proc.poll() is None:
                t.proc.kill()
                t.proc.wait()
    for t in terminals:
        assert t.proc.returncode == 0, f"{block.doc}:{block.line}: {t.command!r} status {t.proc.returncode}: {t.text()}"
