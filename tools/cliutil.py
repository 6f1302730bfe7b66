"""What every ``sdins`` subcommand shares on its command line: a parser whose errors are one line,
argument types with messages that name the value, the one ``--bus SPEC`` option, and the check of an
output path before anything starts (a bad ``--out`` is refused before a bus opens or a file is made).
Nothing heavy is imported here: ``sdins CMD --help`` answers at once.

>>> positive_int("0")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: expected an integer >= 1, got '0'

>>> check_output_path("/proc/no/such/dir/x.jsonl", "--out")
Traceback (most recent call last):
...
ValueError: --out /proc/no/such/dir/x.jsonl: cannot create it: /proc is not writable (No such file or directory)
>>> check_output_path("x.txt", "--record", suffixes=(".log", ".asc", ".blf"))
Traceback (most recent call last):
...
ValueError: --record x.txt: expected a .log, .asc or .blf file, got '.txt'
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, TextIO

from sdins.protocol.transport import BUS_FORMS

if TYPE_CHECKING:
    from sdins.protocol.transport import BusSpec


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr, exit status 2 (its subparsers too:
    ``add_subparsers`` makes them of the parser's own class)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str, kind: type, what: str) -> float:
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    v = _number(text, float, "a number > 0")
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    v = int(_number(text, int, "an integer >= 1"))
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0 (a seed)."""
    v = int(_number(text, int, "an integer >= 0"))
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def check_output_path(
    path: str | Path, option: str, *, suffixes: Sequence[str] | None = None, directory: bool = False
) -> Path:
    """``path`` can be created (or overwritten) by this process; nothing is created here.

    Parameters
    ----------
    path : str or Path
    option : str
        The option that named it, for the message (``--out``).
    suffixes : sequence of str, optional
        Accepted suffixes (lower case, with the dot).
    directory : bool
        ``path`` is a directory (made with its parents later).

    Raises
    ------
    ValueError
        One line naming the option, the path and what is wrong.
    """
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        expected = ", ".join(suffixes[:-1]) + f" or {suffixes[-1]}" if len(suffixes) > 1 else suffixes[0]
        raise ValueError(f"{option} {path}: expected a {expected} file, got {p.suffix or 'no suffix'!r}")
    if p.exists():
        if directory and not p.is_dir():
            raise ValueError(f"{option} {path}: exists and is not a directory")
        if not directory and p.is_dir():
            raise ValueError(f"{option} {path}: is a directory")
        if not directory and not os.access(p, os.W_OK):
            raise ValueError(f"{option} {path}: not writable")
        return p
    ancestor = p.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ValueError(f"{option} {path}: cannot create it: {ancestor} is not a directory")
    try:  # the one reliable test (os.access says yes to root even on /proc): make a file and remove it
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".sdins-probe-")
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create it: {ancestor} is not writable ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def bus_spec(text: str) -> BusSpec:
    """argparse type: a ``--bus`` spec (:func:`sdins.protocol.transport.parse_bus_spec`)."""
    from sdins.protocol.transport import parse_bus_spec

    try:
        return parse_bus_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_bus_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    default: str | None = None,
    required: bool | None = None,
    help_text: str | None = None,
) -> None:
    """The one ``--bus SPEC`` option every sdins command shares (required unless a default is given)."""
    parser.add_argument(
        "--bus",
        type=bus_spec,
        default=None if default is None else bus_spec(default),
        required=(default is None) if required is None else required,
        metavar="SPEC",
        help=help_text or f"the link: {BUS_FORMS}" + (f" (default: {default})" if default else ""),
    )


def control_id(text: str) -> int:
    """argparse type: an 11-bit CAN ID (``0x080``)."""
    try:
        v = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID like 0x080, got {text!r}") from None
    if not 0 <= v < 0x800:
        raise argparse.ArgumentTypeError(f"expected an 11-bit CAN ID (0..0x7FF), got {text!r}")
    return v


LOG_PROGRESS_S = 10.0  # s, a status line's period when stderr is a file or a pipe, not a terminal


class StderrProgress:
    """The command line's status line (:class:`~sdins.protocol.progress.Progress`): on a terminal each
    text over the last (a carriage return, no newline) and a newline once when it ends; into a file or
    a pipe (a log, CI) one whole line every :data:`LOG_PROGRESS_S` and the last text at the end, so a log
    is not one line of thousands of status texts."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self._stream = stream
        self._shown = False
        self._tty: bool | None = None
        self._last_line = -math.inf
        self._pending: str | None = None

    def show(self, text: str) -> None:
        out = self._stream or sys.stderr
        if self._tty is None:
            self._tty = out.isatty()
        if self._tty:
            out.write(f"\r{text}")
            out.flush()
            self._shown = True
            return
        now = time.monotonic()
        if now - self._last_line >= LOG_PROGRESS_S:
            self._last_line = now
            out.write(f"{text}\n")
            out.flush()
            self._pending = None
        else:
            self._pending = text

    def end(self) -> None:
        out = self._stream or sys.stderr
        if self._shown:
            out.write("\n")
            out.flush()
            self._shown = False
        elif self._pending is not None:
            out.write(f"{self._pending}\n")
            out.flush()
            self._pending = None
