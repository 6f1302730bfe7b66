"""The command line's status line: over itself on a terminal, whole lines at a slow pace into a log."""

from __future__ import annotations

import io

from sdins.tools.cliutil import StderrProgress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_whole_lines_and_the_last_text_not_one_line_of_thousands() -> None:
    log = io.StringIO()  # (a file or a pipe: not a terminal)
    p = StderrProgress(log)
    for i in range(1000):  # (all within one LOG_PROGRESS_S)
        p.show(f"t={i}")
    p.end()
    assert log.getvalue() == "t=0\nt=999\n"
    assert "\r" not in log.getvalue()


def test_a_terminal_gets_each_text_over_the_last_and_one_newline_at_the_end() -> None:
    tty = _Terminal()
    p = StderrProgress(tty)
    for i in range(3):
        p.show(f"t={i}")
    p.end()
    p.end()  # (a second end adds nothing)
    assert tty.getvalue() == "\rt=0\rt=1\rt=2\n"
