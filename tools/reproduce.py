"""``sdins reproduce``: the paper's figures 4-16, Monte Carlo figures, ``results.md`` and ``results.json``.

For every case of :data:`tools.cases.CASES` it runs one seeded single run with the paper's initial
angles (the figures) and a seeded Monte Carlo over the independent truth simulator
(:mod:`emulator.paper_truth`), and scores the filter: time to 10 arcsec (first inside, and inside from
then on), RMS error beside the filter's sigma at 30/45/60/120 s, and the NEES of (beta, gamma)
against its 95 % chi-square band.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from sdins.emulator.paper_truth import PaperTruth, simulate_paper_truth
from sdins.filter_service.config import ErectionConfig, preset
from sdins.protocol.units import RAD_TO_ARCSEC

from .cases import CASES, PaperCase, truth_params
from .metrics import BatchResult, nees_band, run_filter, settle_times, time_to_bound
from .mismatch import ISSUE_PADS, SCORE_EPOCHS, PadResult, run_pads, table_markdown

BOUND_ARCSEC = 10.0
REPORT_TIMES_S = (30, 45, 60, 120)
ANGLES = {"beta": 1, "gamma": 2}


@dataclass
class CaseRun:
    """Everything computed for one case: the single run and the Monte Carlo, with the summary."""

    case: PaperCase
    single_truth: PaperTruth
    single: BatchResult
    mc: BatchResult
    summary: dict[str, Any]


def _finite_or_none(value: float) -> float | None:
    return None if not math.isfinite(value) else round(float(value), 4)


def analyse_case(case: PaperCase, n_runs: int, duration_s: float, seed: int) -> CaseRun:
    """Single run and Monte Carlo of one case, scored."""
    cfg = case.config
    n_epochs = round(duration_s / cfg.dt_s)
    if n_epochs < 1:
        raise ValueError(f"duration must be at least one epoch ({cfg.dt_s} s), got {duration_s} s")
    ss_single, ss_mc = np.random.SeedSequence([seed, list(CASES).index(case.name)]).spawn(2)

    single_truth = simulate_paper_truth(
        truth_params(case.name, theta0_deg=case.theta0_deg), 1, n_epochs, seed=ss_single
    )
    single = run_filter(cfg, single_truth)
    mc_theta0 = case.theta0_deg if case.mc_fixed_theta0 else None
    mc_truth = simulate_paper_truth(truth_params(case.name, theta0_deg=mc_theta0), n_runs, n_epochs, seed=ss_mc)
    mc = run_filter(cfg, mc_truth)

    t = single.t
    summary: dict[str, Any] = {
        "case": case.name,
        "description": case.description,
        "figures": list(case.figures),
        "config": asdict(cfg),
        "duration_s": float(t[-1]),
    }
    single_summary: dict[str, Any] = {"theta0_deg": list(case.theta0_deg)}
    for name, k in ANGLES.items():
        err = np.abs(single.error[0, :, k]) * RAD_TO_ARCSEC
        first, stays = time_to_bound(err[1:], t[1:], BOUND_ARCSEC)
        single_summary[name] = {
            "first_inside_s": _finite_or_none(first),
            "stays_inside_s": _finite_or_none(stays),
            "final_error_arcsec": round(float(single.error[0, -1, k] * RAD_TO_ARCSEC), 3),
        }
    summary["single_run"] = single_summary

    mc_summary: dict[str, Any] = {"runs": n_runs, "initial_angles": "fixed" if mc_theta0 else "drawn from P0"}
    settle: dict[str, Any] = {}
    for name, k in ANGLES.items():
        st = settle_times(np.abs(mc.error[:, 1:, k]) * RAD_TO_ARCSEC, t[1:], BOUND_ARCSEC)
        settle[name] = {
            # inverted_cdf picks a sample (no interpolation between a time and a never-settled inf)
            "median_s": _finite_or_none(float(np.quantile(st, 0.5, method="inverted_cdf"))),
            "p90_s": _finite_or_none(float(np.quantile(st, 0.9, method="inverted_cdf"))),
            "never_settled": int(np.sum(~np.isfinite(st))),
        }
    mc_summary["stays_inside_10_arcsec"] = settle
    nees = mc.nees_level()
    nees_mean = np.full(t.size, np.nan)
    nees_mean[1:] = np.mean(nees[:, 1:], axis=0)
    lo, hi = nees_band(n_runs)
    at: dict[str, Any] = {}
    for ts in REPORT_TIMES_S:
        i = round(ts / cfg.dt_s)
        if i >= t.size:
            continue
        at[str(ts)] = {
            "rms_arcsec": {n: round(float(mc.rms[i, k] * RAD_TO_ARCSEC), 4) for n, k in ANGLES.items()},
            "sigma_arcsec": {n: round(float(mc.sigma[i, k] * RAD_TO_ARCSEC), 4) for n, k in ANGLES.items()},
            "rms_over_sigma": {n: round(float(mc.rms[i, k] / mc.sigma[i, k]), 4) for n, k in ANGLES.items()},
            "mean_nees": round(float(nees_mean[i]), 4),
        }
    mc_summary["at"] = at
    inside = (nees_mean[1:] >= lo) & (nees_mean[1:] <= hi)
    mc_summary["nees"] = {
        "band_95": [round(lo, 4), round(hi, 4)],
        "mean_over_epochs": round(float(np.mean(nees_mean[1:])), 4),
        "fraction_of_epochs_in_band": round(float(np.mean(inside)), 4),
        "dof": 2,
    }
    summary["monte_carlo"] = mc_summary
    return CaseRun(case, single_truth, single, mc, summary)


def write_figures(out: Path, runs: list[CaseRun]) -> list[Path]:
    """Figures 4-16 and one Monte Carlo figure per case."""
    from . import figures

    written: list[Path] = []
    by_name = {r.case.name: r for r in runs}
    if "baseline" in by_name:
        r = by_name["baseline"]
        tr = r.single_truth
        p = out / "fig04_integrator_output_y1.png"
        figures.integrator_figure(p, tr.t, tr.m[0, :, 1], tr.readings[0, :, 1])
        written.append(p)
        p = out / "fig05_quantization_noise.png"
        figures.quantization_figure(p, tr.t, tr.quantization_error[0, :, 1], r.case.config.quantum_mps)
        written.append(p)
    if "wiener" in by_name:
        r = by_name["wiener"]
        p = out / "fig14_wiener_drift.png"
        figures.drift_figure(p, r.single_truth.t, r.single_truth.drift[0])
        written.append(p)
    for r in runs:
        for (name, k), fig_no in zip(ANGLES.items(), r.case.figures, strict=True):
            p = out / f"fig{fig_no:02d}_{r.case.name}_{name}.png"
            figures.angle_figure(
                p,
                f"Fig. {fig_no}: {r.case.description}",
                r.single.t,
                r.single_truth.theta[0, :, k],
                r.single.x[0, :, k],
                r.single.sigma[:, k],
                name,
            )
            written.append(p)
        p = out / f"mc_{r.case.name}.png"
        figures.monte_carlo_figure(p, r.case.description, r.mc.t, r.mc.rms, r.mc.sigma, r.mc.x.shape[0])
        written.append(p)
    return written


def _fmt(value: float | None, unit: str = "s") -> str:
    return "> end" if value is None else f"{value:g} {unit}".strip()


def results_markdown(summaries: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The human-readable report of ``results.json``."""
    lines = [
        "# Reproduction of Choi, Lee & Kim: SDINS initial axes erection",
        "",
        f"Seed {meta['seed']}, {meta['runs']} Monte Carlo runs per case, {meta['duration_s']:g} s, "
        f"generated by `sdins reproduce` in {meta['elapsed_s']:.1f} s. Errors are estimate minus truth of "
        "frame (1)'s angles; the truth comes from `emulator.paper_truth`, simulated independently of the "
        "filter's discretisation.",
        "",
        "## Time to 10 arcsec",
        "",
        "| case | single run beta: first / stays | single run gamma: first / stays "
        "| MC beta stays: median / p90 | MC gamma stays: median / p90 |",
        "|---|---|---|---|---|",
    ]
    for s in summaries:
        sr, mc = s["single_run"], s["monte_carlo"]["stays_inside_10_arcsec"]
        lines.append(
            f"| {s['case']} "
            f"| {_fmt(sr['beta']['first_inside_s'])} / {_fmt(sr['beta']['stays_inside_s'])} "
            f"| {_fmt(sr['gamma']['first_inside_s'])} / {_fmt(sr['gamma']['stays_inside_s'])} "
            f"| {_fmt(mc['beta']['median_s'])} / {_fmt(mc['beta']['p90_s'])} "
            f"| {_fmt(mc['gamma']['median_s'])} / {_fmt(mc['gamma']['p90_s'])} |"
        )
    lines += [
        "",
        'The paper reports 29 s (beta) and 37 s (gamma) for its single baseline run. "Stays" is the time '
        "after the last epoch outside 10 arcsec: a run whose error touches 10 arcsec once more at 50 s counts "
        "from then, so the median of it comes later than the time at which the ensemble's RMS error falls "
        "below 10 arcsec (40-45 s for the baseline, the table below).",
        "",
        "## Monte Carlo RMS error and filter sigma (arcsec)",
        "",
        "| case | t [s] | RMS beta | sigma beta | RMS gamma | sigma gamma | mean NEES (beta, gamma) |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        for ts, row in s["monte_carlo"]["at"].items():
            r, g = row["rms_arcsec"], row["sigma_arcsec"]
            lines.append(
                f"| {s['case']} | {ts} | {r['beta']:.2f} | {g['beta']:.2f} | {r['gamma']:.2f} "
                f"| {g['gamma']:.2f} | {row['mean_nees']:.3f} |"
            )
    lines += [
        "",
        "## NEES of (beta, gamma), averaged over runs",
        "",
        "| case | 95 % band | mean over epochs | fraction of epochs inside the band |",
        "|---|---|---|---|",
    ]
    for s in summaries:
        n = s["monte_carlo"]["nees"]
        lines.append(
            f"| {s['case']} | [{n['band_95'][0]:.3f}, {n['band_95'][1]:.3f}] | {n['mean_over_epochs']:.3f} "
            f"| {n['fraction_of_epochs_in_band']:.3f} |"
        )
    lines += [
        "",
        "`large-tilt` starts 4 and 8 sigma outside the filter's initial covariance, so its NEES is "
        "expected above the band early on; every other case draws its initial angles from P0.",
        "",
    ]
    if meta.get("figures"):
        lines += ["## Figures", ""]
        lines += [f"- [{name}]({name})" for name in meta["figures"]]
        lines.append("")
    return "\n".join(lines)


def mismatch_figure(path: Path, pads: list[PadResult]) -> Path:
    """RMS / sigma at 120 s (left) and the RMS over the matched filter's at 60 s (right), per pad and filter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(pads[0].scores)
    fig, (ax_c, ax_r) = plt.subplots(1, 2, figsize=(11, 4.5))
    x = np.arange(len(pads))
    w = 0.8 / len(names)
    for j, name in enumerate(names):
        cons = [p.scores[name].consistency[-1].max() for p in pads]
        ratio = [np.max(p.scores[name].rms_arcsec[1] / p.matched.rms_arcsec[1]) for p in pads]
        ax_c.bar(x + j * w, cons, w, label=name)
        ax_r.bar(x + j * w, ratio, w, label=name)
    for ax, title, goal in (
        (ax_c, "RMS / reported sigma at 120 s (worse axis)", (0.75, 1.25)),
        (ax_r, "RMS / matched filter's RMS at 60 s (worse axis)", (None, 1.15)),
    ):
        for g in goal:
            if g is not None:
                ax.axhline(g, color="k", lw=0.8, ls="--")
        ax.set_xticks(x + w * (len(names) - 1) / 2, [p.name for p in pads], rotation=20, ha="right")
        ax.set_title(title)
        ax.legend()
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reproduce(
    out: Path,
    *,
    n_runs: int = 1000,
    duration_s: float = 120.0,
    seed: int = 2026,
    cases: list[str] | None = None,
    figures: bool = True,
    progress: bool = True,
    mismatch: bool = True,
) -> dict[str, Any]:
    """Run the reproduction and write figures, ``results.json`` and ``results.md`` into ``out``."""
    names = cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise ValueError(f"unknown case(s) {unknown}; expected some of: {', '.join(CASES)}")
    if n_runs < 2:
        raise ValueError(f"--runs must be >= 2 for a Monte Carlo, got {n_runs}")
    for name in names:  # every input checked before anything is made
        dt = CASES[name].config.dt_s
        if round(duration_s / dt) < 1:
            raise ValueError(f"--duration must be at least one epoch ({dt} s) of case {name}, got {duration_s} s")
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    runs: list[CaseRun] = []
    bar = tqdm(names, desc="reproduce", unit="case", disable=not progress, file=sys.stderr)
    for name in bar:
        bar.set_postfix_str(f"{name}: {n_runs} runs")
        runs.append(analyse_case(CASES[name], n_runs, duration_s, seed))
    written = write_figures(out, runs) if figures else []
    pads: list[PadResult] = []
    if mismatch:  # the baseline and the adaptive filter on pads that sway otherwise than the paper's
        if progress:
            print(f"reproduce: mismatch table, {len(ISSUE_PADS)} pads x {n_runs} runs", file=sys.stderr)
        pads = run_pads(list(ISSUE_PADS), {"baseline": ErectionConfig(), "adaptive": preset("adaptive")}, n_runs, seed)
        if figures:
            written.append(mismatch_figure(out / "mismatch.png", pads))
    meta = {
        "seed": seed,
        "runs": n_runs,
        "duration_s": duration_s,
        "elapsed_s": time.perf_counter() - start,
        "figures": [p.name for p in written],
    }
    summaries = [r.summary for r in runs]
    result: dict[str, Any] = {"meta": meta, "cases": {s["case"]: s for s in summaries}}
    md = results_markdown(summaries, meta)
    if pads:
        result["mismatch"] = [
            {
                "pad": p.name,
                "filter": name,
                "epochs_s": list(SCORE_EPOCHS),
                "rms_arcsec": sc.rms_arcsec.tolist(),
                "rms_over_sigma": sc.consistency.tolist(),
                "beyond_3_sigma": sc.beyond_3_sigma.tolist(),
            }
            for p in pads
            for name, sc in [("matched", p.matched), *p.scores.items()]
        ]
        md += (
            "\n\n## Pads that sway otherwise: the baseline beside the adaptive filter\n\n"
            f"{n_runs} runs per pad, 120 s, the same truth for every filter of a pad. `matched` is the filter "
            "told the pad's true sway; `baseline` is told the paper's (fn 0.25 Hz, tau 200 s, sigma_v 0.5 m/s); "
            "`adaptive` only the ranges (fn 0.05-0.6 Hz, tau 10-1000 s, sigma_v 0.05-2 m/s). RMS in arcsec; "
            "RMS / sigma near 1 is an honest sigma, above 1 an overconfident one.\n\n" + table_markdown(pads) + "\n"
        )
    (out / "results.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    (out / "results.md").write_text(md, encoding="utf-8")
    return result
