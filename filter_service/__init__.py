"""sdins filter service: the paper's erection Kalman filter (model: ``docs/model.md``) and the real-time
service around it (:mod:`sdins.filter_service.service`, run by :mod:`sdins.filter_service.live`). The
names a library user needs load from here (``docs/python.md``): the filters and the one factory
(:func:`erection_filter`), their configs, the service, a feed's set-up, a sample and an epoch's result,
the events the service tells its sinks and the sinks (``Outputs``, ``Recorder``), and what a front end
of a user's own meets (``FrontEnd``, ``FeedFront``, ``register_front_end``) and a link (``Link``).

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
    "ServiceConfig": "config",
    "preset": "config",
    "ErectionFilter": "erection",
    "ErectionFilterBatch": "erection",
    "Estimate": "erection",
    "AdaptiveErectionFilter": "adaptive",
    "AdaptiveErectionFilterBatch": "adaptive",
    "SwayIdentified": "adaptive",
    "OneRunFilter": "filters",
    "erection_filter": "filters",
    "erection_filter_batch": "filters",
    "STATE_NAMES": "model",
    "ErectionModel": "model",
    "ErectionService": "service",
    "EpochResult": "results",
    "FeedSetup": "feed_setup",
    "feed_filter_config": "feed_setup",
    "Sample": "samples",
    "EstimateReady": "events",
    "EpochClosed": "events",
    "ServiceEvent": "events",
    "Sink": "sink",
    "Recorder": "sink",
    "Outputs": "outputs",
    "FrontEnd": "front_end",
    "FeedFront": "front_end",
    "Read": "front_end",
    "register_front_end": "fronts",
    "Link": "links",
    "ItemListener": "links",
}

if TYPE_CHECKING:
    from .adaptive import AdaptiveErectionFilter, AdaptiveErectionFilterBatch, SwayIdentified
    from .config import PRESETS, ErectionConfig, ServiceConfig, preset
    from .erection import ErectionFilter, ErectionFilterBatch, Estimate
    from .events import EpochClosed, EstimateReady, ServiceEvent
    from .feed_setup import FeedSetup, feed_filter_config
    from .filters import OneRunFilter, erection_filter, erection_filter_batch
    from .front_end import FeedFront, FrontEnd, Read
    from .fronts import register_front_end
    from .links import ItemListener, Link
    from .model import STATE_NAMES, ErectionModel
    from .outputs import Outputs
    from .results import EpochResult
    from .samples import Sample
    from .service import ErectionService
    from .sink import Recorder, Sink


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PRESETS",
    "STATE_NAMES",
    "AdaptiveErectionFilter",
    "AdaptiveErectionFilterBatch",
    "EpochClosed",
    "EpochResult",
    "ErectionConfig",
    "ErectionFilter",
    "ErectionFilterBatch",
    "ErectionModel",
    "ErectionService",
    "Estimate",
    "EstimateReady",
    "FeedFront",
    "FeedSetup",
    "FrontEnd",
    "ItemListener",
    "Link",
    "OneRunFilter",
    "Outputs",
    "Read",
    "Recorder",
    "Sample",
    "ServiceConfig",
    "ServiceEvent",
    "Sink",
    "SwayIdentified",
    "erection_filter",
    "erection_filter_batch",
    "feed_filter_config",
    "preset",
    "register_front_end",
]
