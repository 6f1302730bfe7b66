"""The README's layout and data flow match the code: every module it names exists, every module is named."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("protocol", "filter_service", "emulator", "tools")


def _section(text: str, start: str, end: str) -> str:
    return text[text.index(start) : text.index(end)]


def test_every_module_is_in_the_layout_and_every_named_one_exists() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    layout = _section(readme, "## Layout", "## Using the filter from Python")
    named = set(re.findall(r"([a-z0-9_]+\.py)\b", layout))
    modules = {p.name for f in FOLDERS for p in (ROOT / f).rglob("*.py") if p.name != "__init__.py"}
    commands = {p.name for p in (ROOT / "tools" / "commands").glob("*.py")}
    missing = sorted(modules - named - commands)  # (the commands: one per subcommand, named as a folder)
    assert not missing, f"README's layout does not name {missing}"
    tests_named = {n for n in named if (ROOT / "tests" / n).exists()}
    unknown = sorted(named - modules - tests_named - {"__init__.py"})
    assert not unknown, f"README's layout names modules that do not exist: {unknown}"
    flow = layout[layout.index("How a frame becomes an estimate") :]
    for path in re.findall(r"([a-z0-9_]+/[a-z0-9_]+\.py)", flow):
        assert (ROOT / path).exists(), path
