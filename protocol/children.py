"""Child processes that end with their parent, however the parent ends (Ctrl-C, SIGTERM, SIGKILL).

:func:`spawn` starts a child the way every sdins process starts one (the demo's emulator and service, the
service's rerun server): on Linux the child is told SIGTERM when its parent dies (``prctl
PR_SET_PDEATHSIG``), so a parent killed with SIGKILL leaves no process behind; each child's own SIGTERM
does what its Ctrl-C does (its files complete).

>>> import sys
>>> p = spawn([sys.executable, "-c", "print('child')"], stdout=subprocess.PIPE)
>>> p.communicate()[0].strip(), p.returncode
('child', 0)
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO


def death_signal() -> Callable[[], None] | None:
    """Linux: a ``preexec_fn`` that has the child get SIGTERM when its parent dies, however it dies
    (even SIGKILL): ``prctl(PR_SET_PDEATHSIG)``. The function is looked up here, in the parent, so that
    the child between fork and exec only calls it (no loader, no import: safe beside other threads).
    The signal comes when the *thread* that started the child ends: start it from the main thread.
    None elsewhere (no such call)."""
    if sys.platform != "linux":
        return None
    import ctypes

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    pr_set_pdeathsig, sigterm = 1, int(signal.SIGTERM)

    def in_child() -> None:  # pragma: no cover (runs in the child, between fork and exec)
        prctl(pr_set_pdeathsig, sigterm)

    return in_child


def spawn(
    cmd: Sequence[str],
    *,
    stdout: int | IO[str] | None = None,
    stderr: int | IO[str] | None = None,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    stdin: int | IO[str] | None = None,
) -> subprocess.Popen[str]:
    """``subprocess.Popen(cmd, ..., text=True)``, the child ending with this process (:func:`death_signal`)."""
    return subprocess.Popen(
        list(cmd), preexec_fn=death_signal(), stdin=stdin, stdout=stdout, stderr=stderr, cwd=cwd, env=env, text=True
    )
