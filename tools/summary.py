"""Summaries of a service run (its JSON lines): time to 10 arcsec, final errors, frame statistics.

>>> rows = [{"t_s": float(t), "state": "ALIGNING", "est_arcsec": {"alpha": 0.0, "beta": 1800.0 + 50 / t,
...          "gamma": 1800.0}, "sigma_arcsec": {"alpha": 1.0, "beta": 1.0, "gamma": 1.0},
...          "truth_arcsec": {"alpha": 0.0, "beta": 1800.0, "gamma": 1800.0}, "frames": {"OK": 3 * t}}
...         for t in range(1, 11)]
>>> s = summarize(rows)
>>> s["beta"]["stays_inside_s"], s["beta"]["final_error_arcsec"]
(5.0, 5.0)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sdins.protocol.receive import format_counts
from sdins.protocol.units import ARCSEC_TO_RAD, GRAVITY_MPS2, MICRO_G_TO_MPS2

from .metrics import time_to_bound

BOUND_ARCSEC = 10.0


def load_jsonl(path: str | Path, *, events: bool = False) -> list[dict[str, Any]]:
    """The epochs of a service's JSON lines (``events=True``: its events instead, the lines with an
    ``"event"`` key: ``link_lost``, ``link_restored``, ``stale_input``)."""
    with Path(path).open(encoding="utf-8") as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return [r for r in rows if ("event" in r) == events]


def summarize(rows: Iterable[dict[str, Any]], bound_arcsec: float = BOUND_ARCSEC) -> dict[str, Any]:
    """Per angle: time to ``bound_arcsec`` (first inside, stays inside), final error and sigma."""
    import numpy as np

    rows = list(rows)
    scored = [r for r in rows if r.get("truth_arcsec")]
    out: dict[str, Any] = {"epochs": len(rows), "scored_epochs": len(scored)}
    if rows:
        out["final_state"] = rows[-1]["state"]
        out["frames"] = rows[-1].get("frames", {})
        converged = [r["t_s"] for r in rows if r["state"] == "CONVERGED"]
        out["first_converged_s"] = converged[0] if converged else None
        az = [r["t_s"] for r in rows if (r.get("azimuth") or {}).get("converged")]
        out["azimuth_converged_s"] = az[0] if az else None
        out["azimuth_floor_arcsec"] = (rows[-1].get("azimuth") or {}).get("floor_arcsec")
        if rows[-1].get("sway"):
            out["sway"] = rows[-1]["sway"]
    if not scored:
        return out
    t = np.array([r["t_s"] for r in scored])
    for name in ("alpha", "beta", "gamma"):
        err = np.array([r["est_arcsec"][name] - r["truth_arcsec"][name] for r in scored])
        first, stays = time_to_bound(np.abs(err), t, bound_arcsec)
        tail = err[-min(30, err.size) :]
        out[name] = {
            "first_inside_s": None if math.isinf(first) else float(first),
            "stays_inside_s": None if math.isinf(stays) else float(stays),
            "final_error_arcsec": float(err[-1]),
            "final_sigma_arcsec": float(scored[-1]["sigma_arcsec"][name]),
            "mean_error_last_30_arcsec": float(tail.mean()),
        }
    # A steady level error that the filter's sigma does not explain looks like an accelerometer bias:
    # b = g * error (beta ~ b_z / g, gamma ~ -b_y / g); no levelling can tell the two apart.
    notes = []
    for name, axis, sign in (("beta", "z", 1.0), ("gamma", "y", -1.0)):
        m, s = out[name]["mean_error_last_30_arcsec"], out[name]["final_sigma_arcsec"]
        if abs(m) > 3 * s:
            bias_ug = sign * m * ARCSEC_TO_RAD * GRAVITY_MPS2 / MICRO_G_TO_MPS2
            notes.append(
                f"{name} settles {m:+.1f} arcsec from the truth ({abs(m) / s:.0f} sigma): that is the tilt plus b/g "
                f"of an accelerometer bias b_{axis} = {bias_ug:+.0f} micro-g, which levelling cannot separate from tilt"
            )
    out["notes"] = notes
    return out


def summary_markdown(s: dict[str, Any]) -> str:
    def fmt(v: float | None, unit: str = " s") -> str:
        return "never" if v is None else f"{v:g}{unit}"

    lines = [
        "| angle | first inside 10 arcsec | stays inside from | final error [arcsec] | final sigma [arcsec] |",
        "|---|---|---|---|---|",
    ]
    for name in ("beta", "gamma", "alpha"):
        if name in s:
            a = s[name]
            lines.append(
                f"| {name} | {fmt(a['first_inside_s'])} | {fmt(a['stays_inside_s'])} | "
                f"{a['final_error_arcsec']:+.2f} | {a['final_sigma_arcsec']:.2f} |"
            )
    lines.append("")
    lines.append(
        f"epochs {s.get('epochs', 0)}, final state {s.get('final_state', '-')}, "
        f"first CONVERGED at {fmt(s.get('first_converged_s'))}"
    )
    if s.get("azimuth_floor_arcsec") is not None:
        lines.append(
            f"azimuth: heading to a sigma of {s['azimuth_floor_arcsec']:.1f} arcsec (gyrocompassing), "
            f"within reach from {fmt(s.get('azimuth_converged_s'))}"
        )
    if s.get("sway"):
        w = s["sway"]
        lines.append(
            f"sway identified: fn {w['fn_hz']:.4f} +- {w['fn_sigma_hz']:.4f} Hz, tau {w['tau_s']:.1f} s "
            f"(x/ {w['tau_factor']:.2f}), sigma_v {w['sigma_v_mps']:.3f} m/s (x/ {w['sigma_v_factor']:.2f})"
            f"{', at the edge of its ranges' if w['at_edge'] else ''}"
        )
    frames = s.get("frames", {})
    if frames:
        lines.append("frames: " + format_counts(frames))
    lines.extend(f"note: {n}" for n in s.get("notes", []))
    return "\n".join(lines)
