"""The demo's reading of the service's stderr (:class:`Relay`): the URLs to open shown at once, its
LISTENING line waited for however long its start takes, the rest kept for an error's text."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from .commands.filter_setup import LISTENING

_SAID = threading.Lock()


def say(text: str) -> None:
    """One line of the demo's own on standard output, whole: in one write, under one lock, so a line
    the relay's thread prints (a URL to open) never has another thread's text inside or after it on
    the same line (``print`` writes its text and its newline apart)."""
    with _SAID:
        sys.stdout.write(f"{text}\n")
        sys.stdout.flush()


class Relay:
    """Reads the service's stderr as it comes: the URLs to open printed at once (``[demo] ...``),
    the rest kept for the error text."""

    SHOWN = ("[filter] rerun web viewer:", "[filter] metrics:")

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self._lines: list[str] = []
        self._ready = threading.Event()  # the service's LISTENING line, or its end
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            self._lines.append(line)
            if line.startswith(LISTENING):
                self._ready.set()
            if line.startswith(self.SHOWN):
                say(f"\n[demo] {line.removeprefix('[filter] ').strip()}")  # (off a status line first)
        self._ready.set()  # (the service ended: no line will come)

    def listening(self, proc: subprocess.Popen[str], say_every_s: float = 30.0) -> bool:
        """Whether the service said it listens (True) or ended first (False), however long its start
        takes (a slow machine's, a VM's imports: minutes); a line every ``say_every_s`` while it has not."""
        start = time.monotonic()
        while not self._ready.wait(say_every_s):
            say(f"[demo] the service is starting ({time.monotonic() - start:.0f} s; Ctrl-C stops)")
        return proc.poll() in (None, 0)

    def text(self, timeout_s: float = 10.0) -> str:
        self._thread.join(timeout_s)
        return "".join(self._lines)
