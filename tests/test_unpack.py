"""A feed profile's compiled unpackers give cantools' own decode, raw and scaled, to the bit."""

from __future__ import annotations

import cantools
import pytest
from cantools.database.can import Message
from hypothesis import given, settings
from hypothesis import strategies as st

from sdins.protocol.feeds.profile_toml import SHIPPED, load_profile
from sdins.protocol.feeds.unpack import compile_unpacker

MESSAGES = [(name, m) for name in SHIPPED for m in load_profile(name).db.messages]


def _cantools(m: Message, data: bytes) -> tuple[dict[str, int], dict[str, object]]:
    raw = m.decode(data, decode_choices=False, scaling=False)
    return raw, {s.name: s.conversion.raw_to_scaled(raw[s.name], False) for s in m.signals}


@pytest.mark.parametrize(("profile", "m"), MESSAGES, ids=[f"{p}-{m.name}" for p, m in MESSAGES])
@settings(max_examples=200, deadline=None, derandomize=True)
@given(data=st.data())
def test_every_shipped_message_unpacks_as_cantools_decodes_it(profile: str, m: Message, data: st.DataObject) -> None:
    unpack = compile_unpacker(m)
    assert unpack is not None, f"{profile} {m.name}: no compiled unpacker (the decoder would fall back to cantools)"
    payload = data.draw(st.binary(min_size=m.length, max_size=m.length))
    raw, values = unpack(payload)
    want_raw, want = _cantools(m, payload)
    assert raw == want_raw, (profile, m.name, payload.hex())
    assert values == want and [type(v) for v in values.values()] == [type(v) for v in want.values()], payload.hex()
    assert list(values) == [s.name for s in m.signals]  # (the message's order: sums over them run in it)


def test_a_layout_it_does_not_unpack_is_left_to_cantools() -> None:
    db = cantools.database.load_string(
        'BO_ 1 F: 4 Vector__XXX\n SG_ X : 0|32@1- (1,0) [0|0] "" Vector__XXX\nSIG_VALTYPE_ 1 X : 1;\n',
        database_format="dbc",
    )
    m = db.get_message_by_name("F")
    assert m.signals[0].is_float and compile_unpacker(m) is None
