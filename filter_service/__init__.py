"""sdins filter service: the paper's erection Kalman filter (model: ``docs/model.md``) and the real-time
service around it (:mod:`sdins.filter_service.service`, run by :mod:`sdins.filter_service.live`).

Frames and units are defined once in :mod:`protocol`.

>>> from sdins.filter_service import ErectionConfig, ErectionFilter
>>> ErectionFilter(ErectionConfig()).step((0.0, 0.0)).x.shape
(12,)
"""

from typing import TYPE_CHECKING, Any

# The public names load on first use (PEP 562): ``import sdins.filter_service.config`` (the command
# line's help) does not pay for numba and scipy.
_EXPORTS = {
    "PRESETS": "config",
    "ErectionConfig": "config",
    "preset": "config",
    "ErectionFilter": "erection",
    "ErectionFilterBatch": "erection",
    "Estimate": "erection",
    "STATE_NAMES": "model",
    "ErectionModel": "model",
}

if TYPE_CHECKING:
    from .config import PRESETS, ErectionConfig, preset
    from .erection import ErectionFilter, ErectionFilterBatch, Estimate
    from .model import STATE_NAMES, ErectionModel


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PRESETS",
    "STATE_NAMES",
    "ErectionConfig",
    "ErectionFilter",
    "ErectionFilterBatch",
    "ErectionModel",
    "Estimate",
    "preset",
]
