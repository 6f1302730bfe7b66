"""sdins filter service: the paper's erection Kalman filter (model: ``docs/model.md``) and the real-time
service around it (:mod:`filter_service.service`, run by :mod:`filter_service.live`).

Frames and units are defined once in :mod:`protocol`.

>>> from sdins.filter_service import ErectionConfig, ErectionFilter
>>> ErectionFilter(ErectionConfig()).step((0.0, 0.0)).x.shape
(12,)
"""

from .config import PRESETS, ErectionConfig, preset
from .erection import ErectionFilter, ErectionFilterBatch, Estimate
from .model import STATE_NAMES, ErectionModel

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
