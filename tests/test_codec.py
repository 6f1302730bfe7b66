"""protocol.codec: round trips over every signal's full range, equality with cantools, strictness."""

from __future__ import annotations

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdins.protocol.codec import Codec, MessageCodec
from sdins.protocol.dbc import dbc_path, load_contract
from sdins.protocol.e2e import e2e_crc
from sdins.protocol.errors import DecodeError, EncodeError, UnknownIdError, WrongDlcError, WrongFrameTypeError

CODEC = Codec.load()
CANTOOLS_DB = cantools.database.load_file(str(dbc_path()))
NAMES = sorted(CODEC.messages)
EXPECTED = {
    "ERECT_Control",
    "ERECT_ControlSecured",
    "ERECT_Authenticator",
    "IMU_DeltaVelocity",
    "IMU_DeltaAngle",
    "IMU_Status",
    "EMU_Truth",
    "EMU_TruthAzimuth",
    "EMU_TruthDrift",
    "ERECT_Estimate",
    "ERECT_Sigma",
    "ERECT_Azimuth",
    "ERECT_Status",
    "ERECT_Counters",
    "ERECT_AzimuthState",
    "IMU_VelocityAccum",
    "IMU_AngleAccum",
    "EMU_EndOfStream",
}


def _raw_strategy(codec: MessageCodec) -> st.SearchStrategy[dict[str, int]]:
    """Raw values over each payload signal's whole allowed range (the DBC's min/max)."""
    return st.fixed_dictionaries({s.name: st.integers(*codec._bounds[s.name]) for s in codec._payload_signals})


def test_contract_has_every_message_and_unit() -> None:
    assert set(NAMES) == EXPECTED
    contract = load_contract()
    units = {s.name: s.unit for m in contract.messages for s in m.signals}
    assert units["DV_X"] == "m/s" and units["DTH_Z"] == "rad" and units["SamplePeriod"] == "s"
    for name in (
        "EST_ALPHA",
        "EST_BETA",
        "EST_GAMMA",
        "SIG_ALPHA",
        "SIG_BETA",
        "SIG_GAMMA",
        "TRUE_ALPHA",
        "TRUE_BETA",
        "TRUE_GAMMA",
    ):
        assert units[name] == "arcsec"
    for name in ("TRUE_DX", "TRUE_DY", "TRUE_DZ"):
        assert units[name] == "meru"
    for m in contract.messages:
        assert m.length == 8 and m.frame_id < 0x800
        secured = m.name in ("ERECT_ControlSecured", "ERECT_Authenticator")  # (the MAC covers the bits)
        assert m.e2e == ((m.name.startswith(("IMU_", "ERECT_")) and not secured) or m.name == "EMU_EndOfStream")


def test_resolution_and_range_of_the_interface() -> None:
    c = load_contract().by_name
    for msg, sig in [
        ("ERECT_Estimate", "EST_BETA"),
        ("ERECT_Estimate", "EST_GAMMA"),
        ("ERECT_Azimuth", "EST_ALPHA"),
        ("ERECT_Sigma", "SIG_BETA"),
    ]:
        s = c[msg].signal(sig)
        assert s.scale <= 0.01
        assert s.raw_max * s.scale >= 20 * 3600  # +-20 deg in arcsec
    s = c["IMU_DeltaAngle"].signal("DTH_X")
    # Earth rate per 1 kHz sample is 0.73 quantum: it survives only through the carry, and over one 1 s
    # epoch it is 729 quanta, resolved to 0.14 %.
    assert 0.5 < 7.2918e-5 / 1000 / s.scale < 1.0
    assert 7.2918e-5 / s.scale > 500
    assert s.raw_max * s.scale * 1000 >= 3.0  # 3 rad/s at 1 kHz
    assert c["IMU_Status"].signal("SampleIndex").raw_max >= 86_400 * 1000  # a day at 1 kHz
    assert c["IMU_DeltaVelocity"].signal("DV_X").scale == 0.02


@pytest.mark.parametrize("name", NAMES)
def test_round_trip_and_equal_to_cantools(name: str) -> None:
    codec = CODEC[name]

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(raw=_raw_strategy(codec), counter=st.integers(0, 14))
    def check(raw: dict[str, int], counter: int) -> None:
        phys = {
            n: (v if codec.spec.signal(n).is_integer else v * codec.spec.signal(n).scale + codec.spec.signal(n).offset)
            for n, v in raw.items()
        }
        data = codec.encode(phys, counter=counter if codec.e2e else None)
        ours = codec.decode(data)
        theirs = CANTOOLS_DB.decode_message(codec.frame_id, data, decode_choices=False)
        assert ours == theirs
        for n, v in phys.items():
            assert ours[n] == v
        if codec.e2e:
            assert ours["Counter"] == counter and ours["CRC"] == e2e_crc(codec.frame_id, data)
            assert codec.crc_ok(data)
        # cantools encodes the same bytes from the same values
        assert CANTOOLS_DB.encode_message(codec.frame_id, ours, strict=False) == data

    check()


@pytest.mark.parametrize("name", NAMES)
def test_batch_equals_scalar(name: str, rng: np.random.Generator) -> None:
    codec = CODEC[name]
    n = 200
    raw = {s.name: rng.integers(*codec._bounds[s.name], endpoint=True, size=n) for s in codec._payload_signals}
    phys = {
        k: v if codec.spec.signal(k).is_integer else v * codec.spec.signal(k).scale + codec.spec.signal(k).offset
        for k, v in raw.items()
    }
    counters = rng.integers(0, 15, size=n)
    batch = codec.encode_many(phys, counters if codec.e2e else None)
    decoded = codec.decode_many(batch)
    for i in range(n):
        one = codec.encode({k: v[i].item() for k, v in phys.items()}, counter=int(counters[i]) if codec.e2e else None)
        assert bytes(batch[i]) == one
        scalar = codec.decode(one)
        assert {k: v[i].item() for k, v in decoded.items()} == scalar


def _frame(**kw: object) -> can.Message:
    base: dict[str, object] = {"arbitration_id": 0x100, "data": bytes(8), "is_extended_id": False}
    base.update(kw)
    return can.Message(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("frame", "error", "text"),
    [
        (_frame(data=bytes(5)), WrongDlcError, "IMU_DeltaVelocity (0x100): expected DLC 8, got 5"),
        (_frame(data=b""), WrongDlcError, "expected DLC 8, got 0"),
        (_frame(arbitration_id=0x7FF), UnknownIdError, "unknown ID 0x7ff; expected one of 0x080"),
        (
            _frame(is_extended_id=True),
            WrongFrameTypeError,
            "expected an 11-bit ID, got the extended ID 0x00000100",
        ),
        (
            _frame(is_fd=True, data=bytes(64)),
            WrongFrameTypeError,
            "expected a classic CAN frame, got a CAN FD frame",
        ),
        (_frame(is_remote_frame=True, data=None, dlc=8), WrongFrameTypeError, "got a remote frame"),
        (_frame(is_error_frame=True), WrongFrameTypeError, "got an error frame"),
    ],
)
def test_strict_decode_says_expected_and_got(frame: can.Message, error: type, text: str) -> None:
    with pytest.raises(error) as info:
        CODEC.decode_frame(frame)
    assert isinstance(info.value, DecodeError) and isinstance(info.value, ValueError)
    assert text in str(info.value)


@pytest.mark.parametrize(
    ("values", "counter", "text"),
    [
        (
            {"SampleTag": 0, "DV_X": 700.0, "DV_Y": 0.0, "DV_Z": 0.0},
            0,
            "DV_X: expected -655.36..655.34 m/s, got 700.0",
        ),
        (
            {"SampleTag": 0, "DV_X": float("nan"), "DV_Y": 0.0, "DV_Z": 0.0},
            0,
            "expected a finite value in m/s",
        ),
        ({"SampleTag": 0, "DV_X": 0.0, "DV_Y": 0.0}, 0, "missing ['DV_Z']"),
        ({"SampleTag": 0, "DV_X": 0.0, "DV_Y": 0.0, "DV_Z": 0.0, "X": 1}, 0, "unknown ['X']"),
        ({"SampleTag": 16, "DV_X": 0.0, "DV_Y": 0.0, "DV_Z": 0.0}, 0, "SampleTag: expected 0..15, got 16"),
        ({"SampleTag": 0, "DV_X": 0.0, "DV_Y": 0.0, "DV_Z": 0.0}, 15, "alive counter 0..14, got 15"),
        ({"SampleTag": 0, "DV_X": 0.0, "DV_Y": 0.0, "DV_Z": 0.0}, None, "alive counter 0..14, got None"),
    ],
)
def test_encode_errors(values: dict[str, float], counter: int | None, text: str) -> None:
    with pytest.raises(EncodeError) as info:
        CODEC["IMU_DeltaVelocity"].encode(values, counter=counter)
    assert text in str(info.value)


def test_saturating_encode_clamps_to_the_range() -> None:
    c = CODEC["ERECT_Estimate"]
    data = c.encode({"EpochTag": 1, "EST_BETA": 1e9, "EST_GAMMA": -1e9}, counter=0, saturate=True)
    v = c.decode(data)
    assert v["EST_BETA"] == pytest.approx(83886.07) and v["EST_GAMMA"] == pytest.approx(-83886.08)


def test_bad_dbc_is_a_value_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "bad.dbc"
    p.write_text('VERSION ""\nBO_ 1 M: 8 X\n SG_ A : 60|8@1+ (1,0) [0|255] "" X\n')
    with pytest.raises(ValueError, match=r"bad\.dbc"):
        load_contract(p)
    with pytest.raises(ValueError, match=r"cannot load"):
        load_contract(tmp_path / "missing.dbc")


def test_the_generated_contract_module_is_what_the_dbc_generates() -> None:
    from sdins.protocol import contract
    from sdins.protocol.generate import generate, module_path

    assert module_path().read_text(encoding="utf-8") == generate(load_contract()), (
        "protocol/contract.py is not what sdins.dbc generates: run python -m sdins.protocol.generate"
    )
    c = load_contract().by_name
    assert contract.State.FAULT == 3 and contract.Command.START == 1  # the value tables
    assert contract.COUNTER_MODULO == 15
    assert contract.SAMPLE_TAG_MODULO == 1 << c["IMU_DeltaVelocity"].signal("SampleTag").length
    assert contract.DV_QUANTUM_MPS == c["IMU_DeltaVelocity"].signal("DV_Z").scale
