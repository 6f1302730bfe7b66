"""A campaign's spec: the TOML file, its grid and its cells (the data model; no engine, no output).

A spec has three tables::

    [campaign]              # runs per cell, seconds per run, the master seed
    runs = 2000
    duration_s = 120
    seed = 2026

    [filter]                # what the filter is told: a preset and/or ErectionConfig keys
    preset = "baseline"
    sway_freq_hz = [0.2, 0.25, 0.3]     # a list is a grid axis

    [truth]                 # what the pad really does: the same keys (and model, theta0_deg, substeps)
    sway_freq_hz = 0.2

Every combination of the axes' values is a cell (filter axes first, then truth axes, each in the
file's order; the last axis varies fastest). A truth key not given takes the filter cell's value:
the pad is what the filter is told unless ``[truth]`` says otherwise (a truth ``preset`` starts from
that preset instead). Cells that resolve to the same truth share its random draws (common random
numbers: a filter axis compares filters on the same pads).

>>> spec = Spec.from_mapping({"campaign": {"runs": 10, "duration_s": 5, "seed": 1},
...                           "filter": {"sway_freq_hz": [0.2, 0.25]}, "truth": {"sway_tau_s": 20.0}})
>>> [c.label for c in spec.cells()]
['filter_sway_freq_hz=0.2', 'filter_sway_freq_hz=0.25']
>>> [c.truth.sway_freq_hz for c in spec.cells()], spec.cells()[0].truth.sway_tau_s
([0.2, 0.25], 20.0)
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from sdins.emulator.paper_truth import PaperTruthParams
from sdins.filter_service.config import PRESETS, ErectionConfig, preset
from sdins.protocol.fields import read_toml

#: ErectionConfig keys that say what a pad does (the rest say what a filter is told).
PHYSICAL_KEYS: tuple[str, ...] = (
    "latitude_deg",
    "sigma_misalignment_deg",
    "sigma_drift_meru",
    "sigma_sway_mps",
    "quantum_mps",
    "sway_freq_hz",
    "sway_tau_s",
    "drift_model",
    "gyro_arw_deg_rt_h",
    "accel_vrw_mps_rt_h",
    "accel_bias_ug",
)
#: Keys only the truth has.
TRUTH_ONLY_KEYS: tuple[str, ...] = ("model", "theta0_deg", "substeps")
TRUTH_MODELS: tuple[str, ...] = ("paper", "pad")
CAMPAIGN_KEYS: tuple[str, ...] = ("runs", "duration_s", "seed", "chunk_runs", "report_every_s", "bound_arcsec")
#: Runs per chunk unless the spec says: a chunk is the unit of work and of random draws (its own
#: seed), fixed by the spec and never by the machine, so results do not depend on the workers.
DEFAULT_CHUNK_RUNS = 1000
#: Runs per chunk of the pad model (a full service run each: seconds per run).
DEFAULT_PAD_CHUNK_RUNS = 10


def _is_axis(value: Any) -> bool:
    return isinstance(value, list)


def _is_grid(key: str, value: Any) -> bool:
    """A grid axis: a list, but for one ``theta0_deg`` triple (a list of lists of them is an axis)."""
    return _is_axis(value) and not (key == "theta0_deg" and value and not _is_axis(value[0]))


def _check_axis(table: str, key: str, value: list[Any]) -> None:
    if not value:
        raise ValueError(f"[{table}] {key}: an empty list is a grid axis with no values")
    if any(isinstance(v, (list, dict)) for v in value) and key != "theta0_deg":
        raise ValueError(f"[{table}] {key}: a grid axis holds plain values, got {value!r}")
    if len({json.dumps(v, sort_keys=True) for v in value}) != len(value):
        raise ValueError(f"[{table}] {key}: a grid axis lists a value twice: {value!r}")


@dataclass(frozen=True)
class Axis:
    """One grid axis: ``table`` (``filter`` or ``truth``), ``key`` and its values."""

    table: str
    key: str
    values: tuple[Any, ...]

    @property
    def column(self) -> str:
        """Its column in results.csv (``filter_sway_freq_hz``)."""
        return f"{self.table}_{self.key}"


@dataclass(frozen=True)
class Cell:
    """One combination of the axes' values.

    Attributes
    ----------
    index : int
        Position in the grid (the first cell is 0).
    values : dict
        Axis column -> value.
    config : ErectionConfig
        What the filter is told.
    truth_model : {"paper", "pad"}
    truth : PaperTruthParams
        What the pad does (for the pad model: the same keys, applied to the pad scenario).
    """

    index: int
    values: dict[str, Any]
    config: ErectionConfig
    truth_model: str
    truth: PaperTruthParams

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.values.items()) or "the one cell"

    @property
    def truth_key(self) -> str:
        """A stable digest of the truth (model and parameters): cells with the same one share draws."""
        blob = json.dumps({"model": self.truth_model, **dataclasses.asdict(self.truth)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Spec:
    """A validated campaign spec.

    Parameters
    ----------
    runs : int
        Monte Carlo runs per cell.
    duration_s : float, s
        Length of each run (a whole number of filter epochs).
    seed : int
        Master seed.
    chunk_runs : int
        Runs per chunk (the unit of work and of seeds).
    report_every_s : float, s
        Spacing of the rows of results.csv (a whole number of epochs; the filter's epoch by default).
    bound_arcsec : float, arcsec
        The goal: time to stay inside this bound (beta and gamma both).
    filter_table, truth_table : dict
        The ``[filter]`` and ``[truth]`` tables as given (lists are axes).
    """

    runs: int
    duration_s: float
    seed: int
    chunk_runs: int
    report_every_s: float | None
    bound_arcsec: float
    filter_table: dict[str, Any]
    truth_table: dict[str, Any]

    # -- reading -----------------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> Spec:
        """Read and validate a spec file (``ValueError``, one line, naming the file)."""
        data = read_toml(path, "the campaign spec")
        try:
            return cls.from_mapping(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def from_mapping(cls, data: dict[str, Any]) -> Spec:
        """Validate a spec's tables; every cell is built here, so a bad value fails before any work."""
        unknown = sorted(set(data) - {"campaign", "filter", "truth"})
        if unknown:
            names = ", ".join(map(repr, unknown))
            raise ValueError(f"unknown table(s) {names}; expected [campaign], [filter], [truth]")
        for name in ("campaign", "filter", "truth"):
            if name in data and not isinstance(data[name], dict):
                raise ValueError(f"[{name}] must be a table")
        camp = dict(data.get("campaign", {}))
        bad = sorted(set(camp) - set(CAMPAIGN_KEYS))
        if bad:
            raise ValueError(
                f"unknown key(s) {', '.join(map(repr, bad))} in [campaign]; expected some of: "
                f"{', '.join(CAMPAIGN_KEYS)}"
            )
        for key in ("runs", "duration_s", "seed"):
            if key not in camp:
                raise ValueError(f"[campaign] needs {key!r}")
        for key, value in camp.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"[campaign] {key} must be a number (no grid here), got {value!r}")
        runs, seed = camp["runs"], camp["seed"]
        if not isinstance(runs, int) or runs < 1:
            raise ValueError(f"[campaign] runs must be a whole number >= 1, got {runs!r}")
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"[campaign] seed must be a whole number >= 0, got {seed!r}")
        duration = float(camp["duration_s"])
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"[campaign] duration_s must be > 0 s, got {camp['duration_s']!r}")
        bound = float(camp.get("bound_arcsec", 10.0))
        if not (math.isfinite(bound) and bound > 0):
            raise ValueError(f"[campaign] bound_arcsec must be > 0 arcsec, got {camp['bound_arcsec']!r}")
        every = camp.get("report_every_s")
        if every is not None and not (math.isfinite(every) and every > 0):
            raise ValueError(f"[campaign] report_every_s must be > 0 s, got {every!r}")
        filt, truth = dict(data.get("filter", {})), dict(data.get("truth", {}))
        known_filter = {f.name for f in fields(ErectionConfig)} | {"preset"}
        bad = sorted(set(filt) - known_filter)
        if bad:
            raise ValueError(
                f"unknown key(s) {', '.join(map(repr, bad))} in [filter]; expected a preset or "
                f"ErectionConfig keys: {', '.join(sorted(known_filter))}"
            )
        known_truth = set(PHYSICAL_KEYS) | set(TRUTH_ONLY_KEYS) | {"preset"}
        told = sorted(set(truth) & (known_filter - known_truth))
        if told:
            raise ValueError(
                f"[truth] {', '.join(map(repr, told))}: what a filter is told, not what a pad does "
                "(dt_s is the filter's epoch, at which the truth is read)"
            )
        bad = sorted(set(truth) - known_truth)
        if bad:
            raise ValueError(
                f"unknown key(s) {', '.join(map(repr, bad))} in [truth]; expected some of: "
                f"{', '.join(sorted(known_truth))}"
            )
        for table, t in (("filter", filt), ("truth", truth)):
            for key, value in t.items():
                if _is_grid(key, value):
                    _check_axis(table, key, value)
        model_values = truth.get("model", "paper")
        for m in model_values if _is_axis(model_values) else [model_values]:
            if m not in TRUTH_MODELS:
                raise ValueError(f"[truth] model must be one of {', '.join(TRUTH_MODELS)}, got {m!r}")
        pad = "pad" in (model_values if _is_axis(model_values) else [model_values])
        chunk = camp.get("chunk_runs", DEFAULT_PAD_CHUNK_RUNS if pad else DEFAULT_CHUNK_RUNS)
        if not isinstance(chunk, int) or chunk < 1:
            raise ValueError(f"[campaign] chunk_runs must be a whole number >= 1, got {chunk!r}")
        spec = cls(runs, duration, seed, chunk, None if every is None else float(every), bound, filt, truth)
        cells = spec.cells()  # every cell's config and truth are validated here
        for c in cells:
            spec.epochs(c.config.dt_s)
        return spec

    # -- the grid ----------------------------------------------------------------------------------
    def axes(self) -> list[Axis]:
        out = []
        for table, t in (("filter", self.filter_table), ("truth", self.truth_table)):
            for key, value in t.items():
                if _is_grid(key, value):
                    out.append(Axis(table, key, tuple(tuple(v) if _is_axis(v) else v for v in value)))
        return out

    def cells(self) -> list[Cell]:
        """Every cell, in grid order; ``ValueError`` naming the first cell with a bad value."""
        axes = self.axes()
        out = []
        for i, combo in enumerate(itertools.product(*(a.values for a in axes))):
            values = {a.column: v for a, v in zip(axes, combo, strict=True)}
            filt = {k: v for k, v in self.filter_table.items() if not _is_grid(k, v)}
            truth = {k: v for k, v in self.truth_table.items() if not _is_grid(k, v)}
            for a, v in zip(axes, combo, strict=True):
                (filt if a.table == "filter" else truth)[a.key] = v
            where = f"cell {i} ({', '.join(f'{k}={v}' for k, v in values.items()) or 'the one cell'})"
            try:
                config = _filter_config(filt)
                model, params = _truth_params(truth, config)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"{where}: {exc}") from None
            out.append(Cell(i, values, config, model, params))
        return out

    def epochs(self, dt_s: float) -> tuple[int, int]:
        """The run's epochs and the epochs between rows, for a filter epoch ``dt_s``."""
        n = self.duration_s / dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(f"duration_s ({self.duration_s:g} s) must be a whole number of epochs ({dt_s:g} s)")
        every = 1.0 if self.report_every_s is None else self.report_every_s / dt_s
        if abs(every - round(every)) > 1e-9 or round(every) < 1:
            raise ValueError(
                f"report_every_s ({self.report_every_s:g} s) must be a whole number of epochs ({dt_s:g} s)"
            )
        return round(n), round(every)

    def canonical(self) -> dict[str, Any]:
        """What decides the numbers (a resumed campaign must have the same)."""
        return {
            "runs": self.runs,
            "duration_s": self.duration_s,
            "seed": self.seed,
            "chunk_runs": self.chunk_runs,
            "report_every_s": self.report_every_s,
            "bound_arcsec": self.bound_arcsec,
            "filter": self.filter_table,
            "truth": self.truth_table,
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.canonical(), sort_keys=True).encode()).hexdigest()[:16]


def _filter_config(filt: dict[str, Any]) -> ErectionConfig:
    filt = dict(filt)
    base = preset(str(filt.pop("preset"))) if "preset" in filt else ErectionConfig()
    return ErectionConfig.from_mapping({**dataclasses.asdict(base), **filt}, where="[filter]")


def _truth_params(truth: dict[str, Any], config: ErectionConfig) -> tuple[str, PaperTruthParams]:
    truth = dict(truth)
    model = str(truth.pop("model", "paper"))
    if "preset" in truth:
        name = str(truth.pop("preset"))
        if name not in PRESETS:
            raise ValueError(f"[truth] unknown preset {name!r}; expected one of: {', '.join(PRESETS)}")
        base = preset(name)
    else:
        base = config
    physical = {k: getattr(base, k) for k in PHYSICAL_KEYS}
    if "theta0_deg" in truth and truth["theta0_deg"] is not None:
        th = truth["theta0_deg"]
        if not (isinstance(th, (list, tuple)) and len(th) == 3):
            raise ValueError(f"[truth] theta0_deg must be [alpha, beta, gamma] in deg, got {th!r}")
        truth["theta0_deg"] = tuple(float(v) for v in th)
    if model == "pad" and "substeps" in truth:
        raise ValueError("[truth] substeps is the paper model's integration step; the pad model has none")
    params = {**physical, **truth, "dt_s": config.dt_s}
    return model, PaperTruthParams(**params)
