"""The feed options the emulator and the service share (``--feed``, ``--mount``, ``--rate``, ...): the
parser's arguments and what they make (a :class:`~sdins.filter_service.feed_setup.FeedSetup`, a
profile at a rate, a serial line's baud rate checked against the datagram rate). Heavy imports inside
the functions, so that ``--help`` answers at once."""

from __future__ import annotations

import argparse
import math
from typing import Any

from sdins.filter_service.config import ErectionConfig


def feed_filter_config_of(feed: Any) -> ErectionConfig:
    from sdins.filter_service.feed_setup import feed_filter_config

    return feed_filter_config(feed.profile)


def feed_setup(args: argparse.Namespace) -> Any:
    """The ``--feed``/``--mount``/``--heading-deg``/``--j1939-source`` arguments as a FeedSetup (None: native)."""
    from sdins.protocol.feeds import NATIVE, parse_mount
    from sdins.protocol.feeds.load import load_feed_profile

    if args.feed in (None, NATIVE):
        for flag, v in (
            ("--mount", args.mount),
            ("--heading-deg", args.heading_deg),
            ("--j1939-source", args.j1939_source),
            ("--rate", getattr(args, "rate", None)),
        ):
            if v is not None:
                raise ValueError(f"{flag} needs --feed (the native feed's axes are the body's)")
        return None
    from sdins.filter_service.feed_setup import FeedSetup

    h = args.heading_deg
    if h is not None and not (math.isfinite(h) and -360.0 <= h <= 360.0):
        raise ValueError(f"--heading-deg must be a finite angle in [-360, 360] deg, got {h!r}")
    profile = with_feed_rate(load_feed_profile(args.feed), getattr(args, "rate", None))
    mount = None if args.mount is None else parse_mount(args.mount, where="--mount")
    if args.j1939_source is not None and getattr(profile, "ids", None) != "j1939":
        raise ValueError(f"--j1939-source: feed {profile.name!r} is not J1939")
    return FeedSetup(profile, mount=mount, heading_deg=args.heading_deg, j1939_source=args.j1939_source)


def with_feed_rate(profile: Any, rate: float | None) -> Any:
    """``--rate``: a serial profile at another of its rates; a CAN profile's must be its own."""
    from sdins.protocol.serial.profile import SerialProfile, with_rate

    if rate is None:
        return profile
    if isinstance(profile, SerialProfile):
        return with_rate(profile, rate)
    if not math.isclose(rate, 1.0 / profile.period_s, rel_tol=1e-9):
        raise ValueError(
            f"--rate {rate:g} Hz: feed {profile.name!r} runs at {1.0 / profile.period_s:g} Hz (its period_s)"
        )
    return profile


def check_serial_line(spec: Any, profile: Any) -> int:
    """The baud rate a serial spec reads ``profile`` at (its ``@baud``, or the profile's); ValueError
    when that line cannot carry the datagram rate, or the feed is not a serial profile."""
    from sdins.protocol.serial.profile import BITS_PER_BYTE_ON_THE_LINE, SerialProfile

    if not isinstance(profile, SerialProfile):
        raise ValueError(
            f"--bus {spec.text}: a serial line carries a serial IMU's datagrams: give --feed stim300 "
            "(or a serial profile)"
        )
    baud = int(spec.kwargs.get("baud", profile.baud))
    need = profile.layout.length * profile.rate_hz
    have = baud / BITS_PER_BYTE_ON_THE_LINE
    if need > have:
        raise ValueError(
            f"--bus {spec.text}: {baud} bit/s carries {have:.0f} bytes/s, but {profile.name}'s "
            f"{profile.layout.length}-byte datagrams at {profile.rate_hz:g} Hz need {need:.0f} (raise the baud rate "
            f"or lower --rate; the profile's is {profile.baud})"
        )
    return baud


def add_feed_arguments(p: argparse.ArgumentParser, *, receiver: bool) -> None:
    from sdins.protocol.feeds.names import SERIAL_SHIPPED, SHIPPED

    g = p.add_argument_group("feed (a real IMU's frames)")
    g.add_argument(
        "--feed",
        default=None,
        metavar="NAME|FILE.toml",
        help=(
            f"feed profile: native (default); CAN {', '.join(SHIPPED)}; serial {', '.join(SERIAL_SHIPPED)}; "
            "or a profile file (docs/feeds.md)"
        ),
    )
    g.add_argument(
        "--mount",
        default=None,
        metavar="R11,...,R33",
        help="rotation from the feed's sensor axes to the body's (body = R sensor, row-major; default: the profile's)",
    )
    if receiver:
        g.add_argument(
            "--heading-deg",
            type=float,
            default=None,
            help="the body's heading (its z axis, clockwise from north), if known",
        )
        g.add_argument(
            "--j1939-source",
            type=lambda t: int(t, 0),
            default=None,
            metavar="SA",
            help="J1939: take only this source address (default: lock the first seen)",
        )
        g.add_argument(
            "--rate",
            type=float,
            default=None,
            metavar="HZ",
            help="a serial IMU's output rate, one its profile allows (default: the profile's)",
        )
