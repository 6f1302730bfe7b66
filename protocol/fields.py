"""Typed, validated records: a numeric field says its unit and its bounds once, where it is declared,
and one check enforces them with a message that names the field, the bound, the unit and the value.

Every configuration record of both processes uses it (the filter's ``ErectionConfig`` and
``ServiceConfig``, the emulator's scenario tables and its paper-model truth), so a bad value reads the
same wherever it comes from.

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Pad:
...     tau_s: float = num(200.0, "s", gt=0.0)
...     latitude_deg: float = num(36.5, "deg", ge=-90.0, le=90.0)
...     tones: int = num(16, "", ge=1, integer=True)
...     def __post_init__(self) -> None:
...         check_fields(self)
>>> Pad(tau_s=20).tau_s
20.0
>>> Pad(tau_s=0.0)
Traceback (most recent call last):
...
ValueError: tau_s must be > 0 s, got 0.0
>>> Pad(latitude_deg=float("nan"))
Traceback (most recent call last):
...
ValueError: latitude_deg must be finite (deg), got nan
>>> Pad(tones=2.5)
Traceback (most recent call last):
...
ValueError: tones must be an integer, got 2.5
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import TypeVar


def read_toml(path: str | Path, what: str) -> dict[str, object]:
    """A TOML file's content; ``ValueError`` naming the file and ``what`` it was to be otherwise.

    >>> read_toml("/nonexistent.toml", "the config")
    Traceback (most recent call last):
    ...
    ValueError: /nonexistent.toml: cannot read the config: No such file or directory
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read {what}: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({what}): {exc}") from exc


Number = TypeVar("Number", int, float)  # a num field's type: its default's


def num(
    default: Number,
    unit: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    integer: bool = False,
) -> Number:
    """A numeric dataclass field with its unit and bounds (``gt``: >, ``ge``: >=, ``le``: <=); typed as
    its default, as :func:`dataclasses.field` is."""
    return dataclasses.field(default=default, metadata={"unit": unit, "gt": gt, "ge": ge, "le": le, "integer": integer})


def check_fields(obj: object, where: str = "") -> None:
    """Check every :func:`num` field of a dataclass instance (floats stored as ``float``).

    Parameters
    ----------
    obj : dataclass instance (frozen ones too)
    where : str
        Put before the field's name in a message (``"scenario: [sway] "``).

    Raises
    ------
    ValueError
        Not a number (or not an integer), not finite, or out of bounds: one line naming the field,
        the bound with its unit, and the value.
    """
    if not dataclasses.is_dataclass(obj):
        raise ValueError(f"{where}check_fields takes a dataclass instance, got {type(obj).__name__}")
    for f in dataclasses.fields(obj):
        m = f.metadata
        if "unit" not in m:
            continue
        v = getattr(obj, f.name)
        unit = m["unit"]
        name = f"{where}{f.name}"
        kind = "an integer" if m["integer"] else "a number"
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{name} must be {kind}{f' ({unit})' if unit else ''}, got {v!r}")
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite{f' ({unit})' if unit else ''}, got {v!r}")
        if m["integer"] and v != int(v):
            raise ValueError(f"{name} must be {kind}{f' ({unit})' if unit else ''}, got {v!r}")
        v = int(v) if m["integer"] else float(v)
        object.__setattr__(obj, f.name, v)
        u = f" {unit}" if unit else ""
        for op, bound, bad in (
            (">", m["gt"], m["gt"] is not None and v <= m["gt"]),
            (">=", m["ge"], m["ge"] is not None and v < m["ge"]),
            ("<=", m["le"], m["le"] is not None and v > m["le"]),
        ):
            if bad:
                raise ValueError(f"{name} must be {op} {bound:g}{u}, got {v!r}")
