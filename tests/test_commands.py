"""tools.commands: the command line apart from the runtime. ``--help`` imports nothing heavy (its time
is in ``sdins bench``), and what a command keeps for its help is the contract's."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sdins.tools.commands import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("can", "numpy", "scipy", "numba", "rerun", "matplotlib", "cantools", "serial")


@pytest.mark.parametrize("command", COMMANDS)
def test_help_imports_nothing_heavy(command: str) -> None:
    code = (
        "import sys, contextlib, io\n"
        "from sdins.tools.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n"
        f"        main([{command!r}, '--help'])\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, e.code\n"
        "assert 'usage: sdins' in out.getvalue()\n"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", f"sdins {command} --help imports {proc.stdout.strip()}"


def test_what_the_commands_keep_for_their_help_is_the_contracts() -> None:
    from sdins.protocol import control as control_frame
    from sdins.protocol import record as recording
    from sdins.protocol.codec import Codec
    from sdins.tools.cases import CASES
    from sdins.tools.commands import control, record, reproduce

    assert record.SUFFIXES == recording.SUFFIXES
    assert control.CONTROL_ID == control_frame.CONTROL_ID == Codec.load()["ERECT_Control"].frame_id
    assert reproduce.CASE_NAMES == tuple(CASES)


def test_the_run_loops_import_no_command_line_module() -> None:
    # (argparse itself comes with cantools; what must not come is our command line)
    code = (
        "import sys\n"
        "import sdins.filter_service.live, sdins.emulator.emulate, sdins.protocol.record, sdins.tools.harness\n"
        "import sdins.tools.bench_service\n"
        "print(sorted(m for m in sys.modules if m.startswith(('sdins.tools.commands', 'sdins.tools.cli'))))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", f"a run loop imports the command line: {proc.stdout.strip()}"
