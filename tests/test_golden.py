"""The same replay gives the same JSON: the committed recording (tests/data) through ``sdins filter
--replay`` against the committed JSON lines made from it, on any x86-64 CPU.

Every discrete field (states, counts, faults, flags, keys, lengths) must be equal; every float within
:data:`REL` of its scale. Compiled code rounds differently on another CPU: OpenBLAS picks its kernels by
the CPU (with or without FMA), numba compiles for the host's. Checked by hand with
``OPENBLAS_CORETYPE=Prescott`` (and ``Sandybridge``: no FMA) against the committed JSON (made on a
Zen with FMA): 367 floats differ, the worst by 8.7e-12 of its scale (a sigma of 233.5 arcsec in the
11th digit); ``NUMBA_CPU_NAME=generic`` changes none. REL is 100x that: 1e-6 arcsec on 1000 arcsec, far
below anything the filter reports, and a change of the filter or its input by 1e-8 still fails.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sdins.filter_service.live import run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService

DATA = Path(__file__).resolve().parent / "data"
REL = 1e-9  # of a float's scale: 100x the worst difference seen between CPUs (module docstring)


def _is_float(v: Any) -> bool:
    return isinstance(v, float) and not isinstance(v, bool)


def json_mismatch(got: Any, want: Any, path: str = "", scale: float = 0.0) -> str | None:
    """Where ``got`` differs from ``want`` beyond :data:`REL` (floats) or at all (the rest), or None.

    A float's scale is the larger of its own size and the largest in its list: the components of one
    vector (a state in mixed units, some near zero) round together, with the vector's size."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or got.keys() != want.keys():
            return f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} != {sorted(want)}"
        for k in want:
            if (m := json_mismatch(got[k], want[k], f"{path}/{k}")) is not None:
                return m
        return None
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return f"{path}: {got!r} != {want!r}"
        s = max((abs(v) for v in want if _is_float(v)), default=0.0)
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            if (m := json_mismatch(g, w, f"{path}/{i}", s)) is not None:
                return m
        return None
    if _is_float(want) and _is_float(got):
        if abs(got - want) <= REL * max(abs(want), scale):
            return None
        return f"{path}: {got!r} != {want!r} (beyond {REL:g} of {max(abs(want), scale):.3g})"
    if type(got) is not type(want) or got != want:
        return f"{path}: {got!r} != {want!r}"
    return None


def test_the_committed_replay_gives_the_committed_json_on_any_cpu(tmp_path: Path) -> None:
    service = ErectionService()
    outputs = Outputs(service, out=tmp_path / "out.jsonl")
    try:
        run_replay(service, DATA / "golden_pad_20s.blf", outputs)
    finally:
        outputs.close()
    got = [json.loads(x) for x in (tmp_path / "out.jsonl").read_text(encoding="utf-8").splitlines()]
    want = [json.loads(x) for x in (DATA / "golden_pad_20s.jsonl").read_text(encoding="utf-8").splitlines()]
    assert len(got) == len(want) == 20
    for g, w in zip(got, want, strict=True):
        assert (m := json_mismatch(g, w, f"epoch {w['epoch']}")) is None, m
    assert sum(w["frames"]["WRONG_CRC"] > 0 for w in want) > 0  # the faults are in the data


@pytest.mark.parametrize(
    ("got", "want", "where"),
    [
        ({"a": [1.0, 2.0 * (1 + 1e-8)]}, {"a": [1.0, 2.0]}, "/a/1"),  # a float off by 1e-8: caught
        ({"a": [1e-22 + 1e-8, 1.0]}, {"a": [1e-22, 1.0]}, "/a/0"),  # near zero, on the vector's scale
        ({"n": 3}, {"n": 4}, "/n"),  # a count: exact
        ({"n": 3.0}, {"n": 3}, "/n"),  # a type
        ({"s": "FAULT"}, {"s": "ALIGNING"}, "/s"),
        ({"a": [1.0]}, {"a": [1.0, 2.0]}, "/a"),
        ({"b": 1}, {"a": 1}, ""),
    ],
)
def test_the_comparison_catches_what_is_not_rounding(got: Any, want: Any, where: str) -> None:
    m = json_mismatch(got, want)
    assert m is not None and m.startswith(where + ":"), m


def test_the_comparison_passes_rounding_on_a_vectors_scale() -> None:
    want = {"x": [1e-22, -5e-18, 0.0104, -0.793], "sigma": 233.51653094212037}
    got = {"x": [1.0443e-22, -5e-18 + 1e-15, 0.0104 * (1 + 1e-12), -0.793], "sigma": 233.51653094415516}
    assert json_mismatch(got, want) is None
