"""A feed profile of either link by name or path: a CAN profile (:mod:`.profile_toml`) or a serial one
(:mod:`sdins.protocol.serial.profile`); the command lines' ``--feed``."""

from __future__ import annotations

from pathlib import Path

from ..fields import read_toml
from ..serial.profile import SerialProfile, load_serial_profile, serial_profile_from_mapping
from .names import SERIAL_SHIPPED, SHIPPED
from .profile import FeedProfile
from .profile_toml import load_profile, profile_from_mapping

#: A feed profile of either link (both meet :class:`~.profile.Profile`; a front end reads its own kind).
AnyProfile = FeedProfile | SerialProfile


def load_feed_profile(name_or_path: str | Path) -> AnyProfile:
    """A feed profile of either link: a CAN one (:func:`load_profile`) or a serial one
    (:func:`~sdins.protocol.serial.profile.load_serial_profile`: a shipped serial name, or a file that
    says ``link = "serial"``). The command lines' ``--feed``.

    Raises
    ------
    ValueError
        As the loaders do.
    """
    text = str(name_or_path)
    if text in SERIAL_SHIPPED:
        return load_serial_profile(text)
    if text in SHIPPED or not (text.endswith(".toml") or "/" in text):
        return load_profile(text)
    path = Path(text)
    data = read_toml(path, "the feed profile")
    if data.get("link") == "serial":
        return serial_profile_from_mapping(data, name=path.stem, path=path)
    return profile_from_mapping(data, name=path.stem, path=path)
