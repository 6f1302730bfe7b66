"""What ``sdins filter`` is made of before it runs: the service from the arguments (preset, config,
feed, keys), checked before a link or a file is opened; the lines it prints first (control, where it
listens, what it waits for); its exit statuses. :mod:`.filter` is the parser, :mod:`.filter_run` the run."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdins.filter_service.config import ErectionConfig, preset

from .feed_args import check_serial_line, feed_filter_config_of, feed_setup

if TYPE_CHECKING:
    from sdins.filter_service.service import ErectionService

EXIT_LINK_LOST = 3
WRONG_LINE_S = 1.0  # a serial line whose bytes carry no datagram of the feed for this long ends the run (4)
EXIT_NO_LEVEL = 4  # the run ended without one epoch: its feed never matched, or it never levelled


def _service_from_args(args: argparse.Namespace) -> ErectionService:
    from sdins.filter_service.config import ServiceConfig
    from sdins.filter_service.service import ErectionService

    feed = feed_setup(args)
    base = None if feed is None else feed_filter_config_of(feed)
    if args.config is not None:
        config = ErectionConfig.from_toml(args.config, base=base)
    elif base is not None:  # a preset's own keys (adaptive: the sway found from the readings) over the feed's
        config = base.replace(**_preset_keys(args.preset))
    else:
        config = preset(args.preset)
    if args.dt is not None:
        config = config.replace(dt_s=args.dt)
    settings = ServiceConfig(
        converged_arcsec=args.converged_arcsec,
        control_id=args.control_id,
        autostart=not args.wait_start,
    )
    return ErectionService(
        config, settings, feed=feed, control_verifier=_control_verifier(args), output_signer=_output_signer(args)
    )


def check(args: argparse.Namespace) -> ErectionService:
    """The inputs of ``sdins filter`` that make its service (preset, config, feed, keys, the link's kind)
    checked before a bus, a port or a file is opened; the service made of them (``ValueError`` naming
    the option otherwise). What ``sdins demo`` asks first, so a bad input makes no folder."""
    service = _service_from_args(args)
    spec = args.bus
    profile = service.feed.profile if service.feed is not None else None
    if spec is not None:
        if profile is not None and profile.link == "serial" and not spec.is_serial:
            raise ValueError(f"--feed {profile.name}: a serial IMU is read with --bus serial:<port>[@baud]")
        if spec.is_serial:
            check_serial_line(spec, profile)
    if args.truth is not None:
        from sdins.protocol.udp_frames import parse_udp

        parse_udp(args.truth)
    return service


def _output_signer(args: argparse.Namespace) -> Any:
    """The output key's signer (``--output-key``, or ``output_key`` in the config's ``[service]``), or
    None: the outputs unauthenticated (as they always were)."""
    from sdins.protocol.secoc import OUTPUT_RESERVE, FreshnessCounter, OutputSigner, check_writable, freshness_path
    from sdins.protocol.secoc_keys import load_key

    key_path, fv_path = args.output_key, args.output_freshness
    if key_path is None and args.config is not None:
        table = service_table(args.config)
        key_path = table.get("output_key")
        fv_path = fv_path if fv_path is not None else table.get("output_freshness")
    if key_path is None:
        return None
    key = load_key(key_path)
    path = Path(fv_path) if fv_path is not None else freshness_path(key, "output-tx")
    check_writable(path)
    return OutputSigner(key, FreshnessCounter(path, reserve=OUTPUT_RESERVE))


def _control_verifier(args: argparse.Namespace) -> Any:
    """The control key's verifier (``--control-key``, or ``control_key`` in the config's ``[service]``),
    or None: control unauthenticated."""
    from sdins.protocol.secoc import FreshnessVerifier, check_writable, freshness_path
    from sdins.protocol.secoc_keys import load_key

    key_path, fv_path = args.control_key, args.control_freshness
    if key_path is None and args.config is not None:
        table = service_table(args.config)
        key_path = table.get("control_key")
        fv_path = fv_path if fv_path is not None else table.get("control_freshness")
    if key_path is None:
        return None
    key = load_key(key_path)
    path = Path(fv_path) if fv_path is not None else freshness_path(key, "control-rx")
    check_writable(path)
    return FreshnessVerifier(key, path)


def waiting_hint(service: ErectionService, control_id: int) -> str:
    """What ``--wait-start`` waits for, and how to send it on this machine (the key's frame with a key)."""
    tap = "--bus <the emulator's tap> with sdins emulate --bus pty --taps 1"
    if service.control.authenticated:
        return (
            "[filter] waiting for START: an ERECT_ControlSecured frame (0x081) signed by the control key "
            f"(on this machine: sdins control start --key <the key file> {tap})"
        )
    return (
        f"[filter] waiting for START: an ERECT_Control frame on ID 0x{control_id:03X} "
        f"(on this machine: sdins control start {tap})"
    )


LISTENING = "[filter] listening on"  # the line a process that starts the service waits for (its readiness)


def control_notice(service: ErectionService) -> str:
    """What the service obeys and signs, said at the start (stderr)."""
    v, signer = service.control.verifier, service.output_signer
    lines = [
        "[filter] control is unauthenticated: any node on the bus can START, RESET or STOP this "
        "service (give --control-key FILE: docs/security.md)"
        if v is None
        else f"[filter] control authenticated: only ERECT_ControlSecured (0x081) frames signed by key "
        f"{v.key_check} are obeyed; freshness in {v.path}"
    ]
    if signer is not None:
        lines.append(
            f"[filter] outputs signed by key {signer.key_check}: an ERECT_Authenticator (0x206) after each "
            f"ERECT_Estimate and ERECT_Status; freshness in {signer.counter.path}"
        )
    return "\n".join(lines)


def service_table(path: str | Path) -> dict[str, str]:
    """The ``[service]`` table of a filter config TOML (``control_key``, ``control_freshness``,
    ``output_key``, ``output_freshness``: paths, relative to the file's folder), empty when it has none.

    Raises
    ------
    ValueError
        An unknown key in it, or a value that is not a string.
    """
    from sdins.protocol.fields import read_toml

    data = read_toml(Path(path), "the config").get("service", {})
    known = {"control_key", "control_freshness", "output_key", "output_freshness"}
    if not isinstance(data, dict) or set(data) - known:
        extra = sorted(set(data) - known) if isinstance(data, dict) else data
        raise ValueError(f"{path}: [service] takes {', '.join(sorted(known))}; got {extra!r}")
    out = {}
    for k, v in data.items():
        if not isinstance(v, str):
            raise ValueError(f"{path}: [service] {k} must be a path (a string), got {v!r}")
        out[k] = str(Path(path).parent / Path(v).expanduser())
    return out


def _preset_keys(name: str) -> dict[str, Any]:
    """What preset ``name`` changes from the paper baseline (the keys a feed's config takes from it)."""
    import dataclasses

    base, chosen = dataclasses.asdict(ErectionConfig()), dataclasses.asdict(preset(name))
    return {k: v for k, v in chosen.items() if v != base[k]}
