"""A campaign's output files: ``results.csv`` (and ``results.parquet`` where pyarrow is present), the
``summary.md`` headline table, and the plots (RMS vs time per cell; heat maps of the time to stay
inside the bound over two grid axes). Numbers are written at full precision (``repr``)."""

from __future__ import annotations

import csv
import itertools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from sdins.protocol.units import RAD_TO_ARCSEC

from .spec import Axis, Spec
from .stats import CellStats, RunInfo

#: results.csv's columns after the grid's.
COLUMNS: tuple[str, ...] = (
    "t_s",
    "rms_beta_arcsec",
    "rms_gamma_arcsec",
    "sigma_beta_arcsec",
    "sigma_gamma_arcsec",
    "stay_inside_median_s",
    "stay_inside_p90_s",
    "beyond_3_sigma",
    "runs",
)
#: Most cells drawn in one RMS plot (the rest are in results.csv).
MAX_LINES = 12


def _value(v: Any) -> Any:
    return "[" + " ".join(map(repr, v)) + "]" if isinstance(v, tuple) else v


def rows(stats: list[CellStats]) -> list[dict[str, Any]]:
    """One row per cell and reported epoch: the grid's columns, then :data:`COLUMNS`."""
    out = []
    for s in stats:
        median, p90 = s.stay_quantile(0.5), s.stay_quantile(0.9)
        for e in range(s.t_s.size):
            out.append(
                {
                    "cell": s.cell.index,
                    **{k: _value(v) for k, v in s.cell.values.items()},
                    "t_s": float(s.t_s[e]),
                    "rms_beta_arcsec": float(s.rms_rad[e, 0] * RAD_TO_ARCSEC),
                    "rms_gamma_arcsec": float(s.rms_rad[e, 1] * RAD_TO_ARCSEC),
                    "sigma_beta_arcsec": float(s.sigma_rad[e, 0] * RAD_TO_ARCSEC),
                    "sigma_gamma_arcsec": float(s.sigma_rad[e, 1] * RAD_TO_ARCSEC),
                    "stay_inside_median_s": median,
                    "stay_inside_p90_s": p90,
                    "beyond_3_sigma": float(s.beyond_3_sigma[e]),
                    "runs": int(s.stay_s.size),
                }
            )
    return out


def _replace(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def write_csv(path: Path, table: list[dict[str, Any]]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=list(table[0]))
            w.writeheader()
            for r in table:
                w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})

    _replace(path, write)


def write_parquet(path: Path, table: list[dict[str, Any]]) -> bool:
    """``results.parquet`` when pyarrow is importable; False (nothing written) otherwise."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    columns = {k: [r[k] for r in table] for k in table[0]}
    _replace(path, lambda tmp: pq.write_table(pa.table(columns), tmp))
    return True


def _fmt_time(t: float) -> str:
    return "never" if math.isinf(t) else f"{t:.0f} s"


def _at(s: CellStats, t: float) -> int | None:
    hits = np.flatnonzero(np.isclose(s.t_s, t))
    return int(hits[0]) if hits.size else None


def summary_markdown(spec: Spec, stats: list[CellStats], info: RunInfo, plots: list[str]) -> str:
    """The headline table: per cell, RMS (sigma) of beta / gamma at 30 s, 60 s and the end, the time
    to stay inside the bound (median, 90 %), and the share beyond 3 sigma at the end."""
    axes = spec.axes()
    end = float(stats[0].t_s[-1])
    times = [t for t in (30.0, 60.0) if t < end] + [end]
    head = ["cell", *[a.column for a in axes]]
    head += [f"RMS (sigma) beta / gamma at {t:g} s, arcsec" for t in times]
    head += [f"stay inside {spec.bound_arcsec:g} arcsec: median / 90 %", "beyond 3 sigma at the end"]
    lines = [
        "# Campaign summary",
        "",
        f"{len(stats)} cell(s) x {spec.runs:,} runs of {spec.duration_s:g} s, seed {spec.seed}, "
        f"{spec.chunk_runs:,} runs a chunk. Truth: {', '.join(sorted({s.cell.truth_model for s in stats}))} model. "
        f"Computed on {info.engine} ({info.workers} worker(s)): {info.run_epochs:,} run-epochs in "
        f"{info.seconds:.1f} s"
        + (f", {info.resumed} of {info.tasks} chunks from an earlier run" if info.resumed else "")
        + ".",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for s in stats:
        cells = [str(s.cell.index), *[str(_value(s.cell.values[a.column])) for a in axes]]
        for t in times:
            e = _at(s, t)
            if e is None:
                cells.append("-")
                continue
            r, g = s.rms_rad[e] * RAD_TO_ARCSEC, s.sigma_rad[e] * RAD_TO_ARCSEC
            cells.append(f"{r[0]:.1f} ({g[0]:.1f}) / {r[1]:.1f} ({g[1]:.1f})")
        cells.append(f"{_fmt_time(s.stay_quantile(0.5))} / {_fmt_time(s.stay_quantile(0.9))}")
        cells.append(f"{s.beyond_3_sigma[-1]:.1%}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "RMS is over the runs; sigma is the RMS of the sigma the filter reports (an honest filter: "
        "RMS near sigma, about 0.3 % beyond 3 sigma). The time to stay inside is per run, from when beta "
        "and gamma both stay inside the bound to the run's end ('never': outside at the end).",
    ]
    if plots:
        lines += ["", "Plots: " + ", ".join(f"[{p}]({p})" for p in plots) + "."]
    lines += ["", "Every row at every epoch is in results.csv."]
    return "\n".join(lines) + "\n"


def plot_rms(path: Path, stats: list[CellStats]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    shown = stats[:MAX_LINES]
    for s in shown:
        for j, ax in enumerate(axs):
            (line,) = ax.semilogy(s.t_s, s.rms_rad[:, j] * RAD_TO_ARCSEC, label=s.cell.label)
            ax.semilogy(s.t_s, s.sigma_rad[:, j] * RAD_TO_ARCSEC, ls=":", color=line.get_color())
    for j, (ax, name) in enumerate(zip(axs, ("beta", "gamma"), strict=True)):
        ax.set_title(f"{name}: RMS error (solid) and filter sigma (dotted)")
        ax.set_xlabel("t, s")
        ax.grid(True, which="both", alpha=0.3)
        if j == 0:
            ax.set_ylabel("arcsec")
    more = f" (first {MAX_LINES} of {len(stats)} cells)" if len(stats) > MAX_LINES else ""
    axs[1].legend(fontsize=7, loc="upper right", title=f"cells{more}", title_fontsize=7)
    fig.tight_layout()
    _replace(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def plot_heatmap(path: Path, stats: list[CellStats], a: Axis, b: Axis, axes: list[Axis], bound: float) -> None:
    """The median time to stay inside over axes ``a`` (rows) and ``b`` (columns); other axes at their
    first value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fixed = {x.column: x.values[0] for x in axes if x not in (a, b)}
    grid = np.full((len(a.values), len(b.values)), np.nan)
    for s in stats:
        v = s.cell.values
        if any(v[k] != fv for k, fv in fixed.items()):
            continue
        grid[a.values.index(v[a.column]), b.values.index(v[b.column])] = s.stay_quantile(0.5)
    shown = np.ma.masked_invalid(np.where(np.isinf(grid), np.nan, grid))
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="0.85")  # never inside at the end: grey
    fig, ax = plt.subplots(figsize=(1.2 * len(b.values) + 3, 0.7 * len(a.values) + 2.2))
    finite = grid[np.isfinite(grid)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    im = ax.imshow(shown, cmap=cmap, aspect="auto", vmin=lo, vmax=hi if hi > lo else lo + 1.0)
    for i, j in itertools.product(range(grid.shape[0]), range(grid.shape[1])):
        txt = "never" if np.isinf(grid[i, j]) else ("" if np.isnan(grid[i, j]) else f"{grid[i, j]:.0f}")
        light = np.isfinite(grid[i, j]) and (grid[i, j] - lo) < 0.5 * (hi - lo)
        dark = np.isfinite(grid[i, j]) and not light
        ax.text(j, i, txt, ha="center", va="center", fontsize=8, color="w" if dark else "k")
    ax.set_xticks(range(len(b.values)), [str(_value(v)) for v in b.values])
    ax.set_yticks(range(len(a.values)), [str(_value(v)) for v in a.values])
    ax.set_xlabel(b.column)
    ax.set_ylabel(a.column)
    rest = ", ".join(f"{k}={_value(v)}" for k, v in fixed.items())
    ax.set_title(f"median time to stay inside {bound:g} arcsec, s" + (f"\n({rest})" if rest else ""), fontsize=9)
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    _replace(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def write_report(out: Path, spec: Spec, stats: list[CellStats], info: RunInfo) -> list[str]:
    """Write every output file into ``out``; returns their names."""
    table = rows(stats)
    write_csv(out / "results.csv", table)
    written = ["results.csv"]
    if write_parquet(out / "results.parquet", table):
        written.append("results.parquet")
    plots = ["rms.png"]
    plot_rms(out / "rms.png", stats)
    axes = [a for a in spec.axes() if len(a.values) > 1]
    for a, b in list(itertools.combinations(axes, 2))[:3]:
        name = f"stay_{a.column}_vs_{b.column}.png"
        plot_heatmap(out / name, stats, a, b, axes, spec.bound_arcsec)
        plots.append(name)
    (out / "summary.md").write_text(summary_markdown(spec, stats, info, plots), encoding="utf-8")
    return [*written, "summary.md", *plots]
