"""``sdins emulate``'s fault and intruder options: the argument types (a window, a stuck axis, a
fraction), their groups in the parser, and the scenario they change."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from sdins.emulator.scenario import STUCK_AXES, Scenario, Stuck, Window, load_scenario

from ..cliutil import nonneg_int


def _window(text: str) -> Window:
    try:
        at, dur = (float(x) for x in text.split(":"))
        return Window(at_s=at, duration_s=dur)
    except (ValueError, TypeError) as exc:
        raise argparse.ArgumentTypeError(f"expected AT_S:DURATION_S, got {text!r} ({exc})") from None


def _stuck(text: str) -> Stuck:
    try:
        axis, at, dur = text.split(":")
        return Stuck(axis=axis, at_s=float(at), duration_s=float(dur))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected AXIS:AT_S:DURATION_S with AXIS one of {', '.join(STUCK_AXES)}, got {text!r} ({exc})"
        ) from None


def _rate(text: str) -> float:
    v = float(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in 0..1, got {text!r}")
    return v


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario with the CLI's overrides (rate, fault options) applied."""
    sc = load_scenario(args.scenario)
    if args.rate is not None:
        sc = sc.at_rate(args.rate)
    f = sc.faults
    changes: dict[str, Any] = {}
    for name in (
        "drop_rate",
        "duplicate_rate",
        "reorder_rate",
        "bad_crc_rate",
        "byte_drop_rate",
        "byte_insert_rate",
        "cut_short_rate",
        "power_up_noise_bytes",
    ):
        v = getattr(args, name)
        if v is not None:
            changes[name] = v
    if args.burst:
        changes["burst"] = f.burst + tuple(args.burst)
    if args.silence:
        changes["silence"] = f.silence + tuple(args.silence)
    if args.stuck:
        changes["stuck"] = f.stuck + tuple(args.stuck)
    if args.restart:
        changes["restart_s"] = f.restart_s + tuple(args.restart)
    if args.status_invalid:
        changes["status_invalid"] = f.status_invalid + tuple(args.status_invalid)
    if changes:
        sc = sc.replace(faults=replace(f, **changes))
    return sc


def add_intruder_arguments(p: argparse.ArgumentParser) -> None:
    """``--inject-control``, ``--replay-control``: control frames of a node without the key."""
    i = p.add_argument_group("the intruder: control frames of a node without the key (docs/security.md)")
    i.add_argument(
        "--inject-control",
        action="append",
        default=None,
        metavar="CMD@AT[:EVERY]",
        help="an unauthenticated ERECT_Control (reset@5:1: RESET at 5 s, then every second)",
    )
    i.add_argument(
        "--replay-control",
        action="append",
        default=None,
        metavar="ID#HEX@AT[:EVERY]",
        help="a recorded frame sent again (081#020100CC871716F3@5:1, as sdins control --dry-run prints it)",
    )


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    """The frame faults added to the scenario's, and a serial line's."""
    g = p.add_argument_group("faults (added to the scenario's)")
    g.add_argument("--drop", dest="drop_rate", type=_rate, default=None, help="random frame loss, fraction")
    g.add_argument("--duplicate", dest="duplicate_rate", type=_rate, default=None, help="duplicated frames, fraction")
    g.add_argument("--reorder", dest="reorder_rate", type=_rate, default=None, help="swapped frame pairs, fraction")
    g.add_argument("--bad-crc", dest="bad_crc_rate", type=_rate, default=None, help="frames with a bad CRC, fraction")
    g.add_argument("--burst", type=_window, action="append", metavar="AT:DUR", help="lose every frame for DUR s")
    g.add_argument("--silence", type=_window, action="append", metavar="AT:DUR", help="IMU silent for DUR s")
    g.add_argument("--stuck", type=_stuck, action="append", metavar="AXIS:AT:DUR", help="an axis stuck for DUR s")
    g.add_argument("--restart", type=float, action="append", metavar="AT", help="IMU restart at AT s")
    s = p.add_argument_group("a serial line's faults (--bus serial-pty/serial:; --bad-crc flips a byte)")
    s.add_argument("--byte-drop", dest="byte_drop_rate", type=_rate, default=None, help="a byte lost, per datagram")
    s.add_argument(
        "--byte-insert", dest="byte_insert_rate", type=_rate, default=None, help="a stray byte, per datagram"
    )
    s.add_argument(
        "--cut-short", dest="cut_short_rate", type=_rate, default=None, help="datagrams ended early, fraction"
    )
    s.add_argument(
        "--power-up-noise",
        dest="power_up_noise_bytes",
        type=nonneg_int,
        default=None,
        metavar="N",
        help="N random bytes before the first datagram",
    )
    s.add_argument(
        "--status-invalid",
        type=_window,
        action="append",
        metavar="AT:DUR",
        help="the sensors flagged invalid for DUR s",
    )
