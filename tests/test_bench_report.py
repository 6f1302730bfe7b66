"""tools.bench_report: docs/performance.md's table is generated from sdins bench's JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdins.tools import bench
from sdins.tools.bench_report import BEGIN, END, readme_block, render_markdown, update_readme

ROOT = Path(__file__).resolve().parents[1]


def test_the_docs_table_is_the_one_generated_from_docs_bench_json() -> None:
    results = json.loads((ROOT / "docs" / "bench.json").read_text(encoding="utf-8"))
    assert readme_block(ROOT / "docs" / "performance.md") == render_markdown(results), (
        "docs/performance.md's table was edited by hand or docs/bench.json changed: run make bench"
    )


def test_a_small_real_bench_writes_json_and_regenerates_the_table(tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n\n{BEGIN}\nold table\n{END}\n\nafter\n", encoding="utf-8")
    out = tmp_path / "bench.json"
    options = bench.BenchOptions(
        runs=200, epochs=5, steps=40, codec_frames=200, seed=3, skip_service=True, json=str(out), readme=str(readme)
    )
    assert bench.run_bench(options) == 0
    results = json.loads(out.read_text(encoding="utf-8"))
    assert [s["runs"] for s in results["monte_carlo_scaling"]] == [100, 200]
    st = results["step"]
    assert max(st["max_x_diff"], st["max_P_diff"], st["max_innovation_diff"], st["max_S_diff"]) <= 1e-9
    text = readme.read_text(encoding="utf-8")
    assert text.startswith("# x\n\nbefore\n\n") and text.endswith("\n\nafter\n") and "old table" not in text
    block = readme_block(readme)
    assert block == render_markdown(results)
    assert f"**x{st['speedup']:.1f}** (median of {st['rounds']} rounds" in block and f"{st['ours_us']:.2f} us" in block
    assert st["speedup_min"] <= st["speedup"] <= st["speedup_max"]
    update_readme(readme, results)  # idempotent
    assert readme.read_text(encoding="utf-8") == text


def test_only_runs_the_named_parts_of_the_one_registry_and_merges_them(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    out.write_text(json.dumps({"campaign": {"kept": True}}), encoding="utf-8")
    assert bench.run_bench(bench.BenchOptions(only="step", steps=40, json=str(out))) == 0
    results = json.loads(out.read_text(encoding="utf-8"))
    assert results["campaign"] == {"kept": True}  # what was not asked for is kept
    assert results["step"]["steps"] == 40 and results["step"]["measured"].count("-") == 2  # with its date
    assert "monte_carlo" not in results  # nothing else ran
    names = [p.name for p in bench.PARTS]
    assert len(set(names)) == len(names)
    with pytest.raises(ValueError, match=r"unknown part.*expected monte_carlo, step, codec"):
        bench.run_bench(bench.BenchOptions(only="nope", json=str(out)))
