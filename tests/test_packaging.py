"""What ``pip install .`` puts into a user's site-packages: one package, ``sdins``, that works alone."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_pip_install_target_puts_exactly_one_package_that_works_alone(tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target), str(ROOT)],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    top = sorted(p.name for p in target.iterdir() if p.name not in ("bin",) and not p.name.endswith(".dist-info"))
    assert top == ["sdins"], f"pip install put {top} into site-packages"
    code = (
        "import sdins, sdins.protocol.codec as c, sdins.emulator.scenario as s, sdins.tools.cli;"
        "assert sdins.__file__.startswith(sys.argv[1]), sdins.__file__;"
        "c.Codec.load(); s.load_scenario('pad-default'); print('ok')"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    proc = subprocess.run(
        [sys.executable, "-c", f"import sys; {code}", str(target)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.stdout.strip() == "ok", proc.stderr


def test_every_subpackage_is_in_the_package_list() -> None:
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["packages"])
    found = {"sdins"}
    for folder in ("emulator", "filter_service", "protocol", "tools"):
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add("sdins." + ".".join(init.parent.relative_to(ROOT).parts))
    for data in (ROOT / "emulator" / "scenarios",):  # data folders shipped as packages
        found.add("sdins." + ".".join(data.relative_to(ROOT).parts))
    assert listed == found, f"pyproject.toml packages: missing {sorted(found - listed)}, extra {sorted(listed - found)}"
