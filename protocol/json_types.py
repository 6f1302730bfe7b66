"""The JSON the service and its tools write (the epoch lines, the summaries, ``/status``): its types.

A :data:`JsonObject` is what ``json.dumps`` takes of an object: its values are strings, numbers,
booleans, None, and sequences and mappings of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeAlias

#: (read-only containers: a ``dict[str, float]`` or a ``list[str]`` is one, as ``json.dumps`` takes it)
JsonValue: TypeAlias = "str | int | float | bool | Sequence[JsonValue] | Mapping[str, JsonValue] | None"
JsonObject: TypeAlias = "dict[str, JsonValue]"

__all__ = ["JsonObject", "JsonValue"]
