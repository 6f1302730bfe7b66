"""The same replay gives the same JSON, bit for bit: the committed recording (tests/data) through
``sdins filter --replay`` against the committed JSON lines made from it."""

from __future__ import annotations

import json
from pathlib import Path

from sdins.filter_service.live import Outputs, run_replay
from sdins.filter_service.service import ErectionService

DATA = Path(__file__).resolve().parent / "data"


def test_the_committed_replay_gives_the_committed_json_bit_for_bit(tmp_path: Path) -> None:
    service = ErectionService()
    outputs = Outputs(service, out=tmp_path / "out.jsonl")
    try:
        run_replay(service, DATA / "golden_pad_20s.blf", outputs)
    finally:
        outputs.close()
    got = (tmp_path / "out.jsonl").read_text(encoding="utf-8").splitlines()
    want = (DATA / "golden_pad_20s.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(got) == len(want) == 20
    for g, w in zip(got, want, strict=True):
        if g != w:  # name the first field that differs
            gj, wj = json.loads(g), json.loads(w)
            diff = sorted(k for k in wj if gj.get(k) != wj[k])
            raise AssertionError(f"epoch {wj['epoch']} differs in {diff}: got {[gj.get(k) for k in diff]}")
    assert sum(json.loads(w)["frames"]["WRONG_CRC"] > 0 for w in want) > 0  # the faults are in the data
