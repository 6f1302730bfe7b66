"""A feed profile's recording through the whole service, as ``sdins filter --replay --feed`` runs it
(tests/test_odd_frames.py, tests/test_feed_fuzz.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import can

from sdins.filter_service.feed_setup import FeedSetup, feed_filter_config
from sdins.filter_service.live import run_replay
from sdins.filter_service.outputs import Outputs
from sdins.filter_service.service import ErectionService
from sdins.protocol.feeds import load_profile


def replay_feed(frames: list[can.Message], profile: str, out: Path) -> tuple[list[dict[str, Any]], ErectionService]:
    """The epochs' JSON objects and the service after ``frames`` of feed ``profile`` (JSON lines in ``out``)."""
    p = load_profile(profile)
    service = ErectionService(feed_filter_config(p), feed=FeedSetup(p))
    outputs = Outputs(service, out=out)
    try:
        run_replay(service, frames, outputs)
    finally:
        outputs.close()
    return [e for e in map(json.loads, out.read_text().splitlines()) if "epoch" in e], service
