"""Serial IMUs: the parametrised CRC, the datagram layout, the framer in a noisy byte stream and the
STIM300 profile, checked byte by byte against its datasheet (Safran Sensonor TS1524 rev. 31)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sdins.protocol.crc import Crc, crc8
from sdins.protocol.feeds.names import SERIAL_SHIPPED
from sdins.protocol.serial import Checksum, DatagramFramer, Field, Layout, xbus
from sdins.protocol.serial.codec import SerialDecoder
from sdins.protocol.serial.encode import SerialEncoder
from sdins.protocol.serial.profile import SerialProfile, load_serial_profile, serial_profile_from_mapping, with_rate
from sdins.protocol.units import DEG_TO_RAD


def _crc32_bitwise(data: bytes) -> int:
    """TS1524 section 5.5.7 written out bit by bit (MSB first, seed 0xFFFFFFFF, no final XOR), apart
    from the table-driven :class:`Crc` it checks."""
    crc = 0xFFFFFFFF
    for b in data:
        crc ^= b << 24
        for _ in range(8):
            crc = ((crc << 1) ^ 0x04C11DB7) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
    return crc


@pytest.mark.parametrize(
    ("params", "check"),
    [  # the catalogue's check values (CRC of b"123456789"), R. Williams' model as RevEng lists it
        ((32, 0x04C11DB7, 0xFFFFFFFF, 0, False, False), 0x0376E6E7),  # CRC-32/MPEG-2 (STIM300, KVH)
        ((32, 0x04C11DB7, 0xFFFFFFFF, 0xFFFFFFFF, True, True), 0xCBF43926),  # CRC-32/ISO-HDLC
        ((32, 0x04C11DB7, 0xFFFFFFFF, 0xFFFFFFFF, False, False), 0xFC891918),  # CRC-32/BZIP2
        ((16, 0x8005, 0, 0, True, True), 0xBB3D),  # CRC-16/ARC
        ((16, 0x1021, 0xFFFF, 0, False, False), 0x29B1),  # CRC-16/IBM-3740
        ((8, 0x1D, 0xFF, 0xFF, False, False), 0x4B),  # CRC-8/SAE-J1850
    ],
)
def test_the_crc_gives_the_catalogue_check_values(params: tuple[int, int, int, int, bool, bool], check: int) -> None:
    assert Crc(*params).compute(b"123456789") == check


def test_the_crc_agrees_with_the_bitwise_one_and_the_crc8() -> None:
    rng = np.random.default_rng(3)
    mpeg2 = Crc(32, 0x04C11DB7, 0xFFFFFFFF, 0)
    j1850 = Crc(8, 0x1D, 0xFF, 0xFF)
    for n in (0, 1, 4, 34, 57, 200):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert mpeg2.compute(data) == _crc32_bitwise(data), n
        assert j1850.compute(data) == crc8(data, 0x1D, 0xFF, 0xFF), n
    with pytest.raises(ValueError, match="width"):
        Crc(12, 0x80F, 0, 0)
    with pytest.raises(ValueError, match="x\\^0"):
        Crc(16, 0x1020, 0, 0)


def test_the_zlib_path_of_a_32_bit_crc_is_the_tables() -> None:
    """zlib's polynomial in C, every way of taking it (init, final XOR, reflected in or out), is the
    table's byte by byte."""
    import itertools

    rng = np.random.default_rng(4)
    for init, xorout, refin, refout in itertools.product(
        (0, 0xFFFFFFFF, 0x12345678), (0, 0xFFFFFFFF, 0x0F0F0F0F), (False, True), (False, True)
    ):
        c = Crc(32, 0x04C11DB7, init, xorout, refin, refout)
        for n in (0, 1, 3, 36, 101):
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            assert c.compute(data) == c._compute_table(data), (hex(init), hex(xorout), refin, refout, n)


def _stim300_0x93(
    gyro: list[int], acc: list[int], incl: list[int], status: tuple[int, int, int], n: int, lat: int
) -> bytes:
    """A 0x93 datagram built from TS1524 Table 5-20 byte by byte: the identifier (Table 5-21), three
    24-bit two's complement values MSB first and a STATUS byte per group (gyro, accelerometer,
    inclinometer), the counter, the latency MSB first, then the CRC-32 (section 5.5.7) over the 34
    bytes and the 2 dummy zero bytes of Table 5-22, MSB first."""
    b = bytearray([0x93])
    for values, s in zip((gyro, acc, incl), status, strict=True):
        for v in values:
            b += (v & 0xFFFFFF).to_bytes(3, "big")
        b.append(s)
    b.append(n)
    b += lat.to_bytes(2, "big")
    assert len(b) == 34
    return bytes(b) + _crc32_bitwise(bytes(b) + b"\x00\x00").to_bytes(4, "big")


def test_a_stim300_datagram_from_the_datasheet_decodes_to_its_documented_values() -> None:
    p = load_serial_profile("stim300")
    assert (p.layout.length, p.layout.body_length) == (38, 34)
    # Equation 2: 2^-21 deg per count of incremental angle; the 24-bit range is [-4 deg, 4 deg)
    # Equation 4 (10 g): 2^-22 m/s per count of incremental velocity; range [-2 m/s, 2 m/s)
    raw = _stim300_0x93([1, -1, -(1 << 23)], [(1 << 23) - 1, 0, 41943], [0, 0, 0], (0, 0, 0), 217, 506)
    (r,) = SerialDecoder(dataclasses.replace(p, max_rate_rad_s=1e9, max_accel_mps2=1e9)).feed(raw, 1.0)
    assert r.gyro is not None and r.accel is not None
    np.testing.assert_array_equal(r.gyro, np.array([2.0**-21, -(2.0**-21), -4.0]) * DEG_TO_RAD)
    np.testing.assert_array_equal(r.accel, [((1 << 23) - 1) * 2.0**-22, 0.0, 41943 * 2.0**-22])
    assert r.counter == 217 and r.arrival_s == 1.0


#: A KVH 1750 normal mode message as a public driver's test publishes it (the CRC-32 of its first 32
#: bytes is its last 4: the layout and the CRC's parameters agree): rate mode (=ROTFMT,RATE), status
#: 0x77 (all six sensors valid), sequence 71, 20 degrees.
KVH_FRAME = bytes.fromhex("fe81ff55 bc646c1e 3c3ff981 3b3c1e78 bc065fb7 bb2fbd79 3f7e9800 77 47 0014 168d8b1d")


def test_a_kvh_1750_message_decodes_to_its_fields_and_a_cleared_valid_bit_drops_its_group() -> None:
    """The published message through the shipped profile set to rate mode (a user's =ROTFMT,RATE):
    the floats, in rad/s and g, the sequence number as the counter; with gyro y's valid bit clear the
    gyros' reading is dropped (counted), the accelerometers' kept; the emulator's message re-decodes
    to what it meant within the float's step."""
    import struct
    import tomllib

    shipped = load_serial_profile("kvh-1750")
    assert shipped.layout.length == 36 and shipped.layout.checks(KVH_FRAME)
    data = tomllib.loads(shipped.path.read_text())
    data["gyro"] = {**data["gyro"], "quantity": "rate", "unit": "rad/s"}
    p = serial_profile_from_mapping(data, name="kvh-rate", path=shipped.path)
    want = struct.unpack(">6f", KVH_FRAME[4:28])
    (r,) = SerialDecoder(p).feed(KVH_FRAME, 3.0)
    assert r.gyro is not None and r.accel is not None and r.counter == 71
    np.testing.assert_array_equal(r.gyro, want[:3])
    np.testing.assert_allclose(r.accel, np.array(want[3:]) * 9.80665, rtol=1e-15)
    body = bytearray(KVH_FRAME[:32])
    body[28] = 0x75  # gyro y not valid
    bad = bytes(body) + p.layout.check_value(body).to_bytes(4, "big")
    dec = SerialDecoder(p)
    (r2,) = dec.feed(bad, 4.0)
    assert r2.gyro is None and r2.accel is not None and dec.counts["invalid_status"] == 1
    enc = SerialEncoder(shipped)
    sent_g, sent_a = np.array([1.2e-6, -3.4e-7, 5.6e-6]), np.array([0.01, -0.02, 9.81])
    (back,) = SerialDecoder(shipped).feed(enc.datagram(sent_g, sent_a), 0.0)
    assert back.gyro is not None and back.accel is not None and back.counter == 0
    np.testing.assert_allclose(back.gyro, sent_g, rtol=2.0**-23)  # float32: half a step of 2^-23 relative
    np.testing.assert_allclose(back.accel, sent_a, rtol=2.0**-23)


def test_a_status_bit_invalidates_its_group_and_a_warning_is_only_counted() -> None:
    """Table 5-23: bit 6 (start-up) in the gyro STATUS byte: the gyros are not believed, the
    accelerometers are; bit 5 (outside operating conditions): counted, believed."""
    p = load_serial_profile("stim300")
    dec = SerialDecoder(p)
    (r,) = dec.feed(_stim300_0x93([5, 5, 5], [7, 7, 7], [0, 0, 0], (0x40, 0, 0), 0, 0), 0.0)
    assert r.gyro is None and r.accel is not None
    (r,) = dec.feed(_stim300_0x93([5, 5, 5], [7, 7, 7], [0, 0, 0], (0x20, 0, 0), 1, 0), 0.0)
    assert r.gyro is not None
    assert dec.counts["invalid_status"] == 1 and dec.counts["status_warning"] == 1
    assert dec.feed(_stim300_0x93([5, 5, 5], [7, 7, 7], [0, 0, 0], (0x80, 0x08, 0), 2, 0), 0.0) == []


def test_the_counter_counts_internal_samples() -> None:
    """Section 7.5.2.2.18: the counter counts the 2000 samples/s internal samples; at 125 Hz it steps
    by 16 a datagram, so the sample counter runs modulo 16."""
    p = with_rate(load_serial_profile("stim300"), 125.0)
    assert (p.counter_step, p.counter_modulo, p.period_s) == (16, 16, 0.008)
    enc, dec = SerialEncoder(p), SerialDecoder(p)
    counters = [r.counter for k in range(40) for r in dec.feed(enc.datagram(np.zeros(3), np.zeros(3)), k * p.period_s)]
    assert counters == [k % 16 for k in range(40)]
    with pytest.raises(ValueError, match="125, 250, 500, 1000, 2000"):
        with_rate(p, 300.0)


def test_the_emulator_datagrams_decode_to_what_it_meant_to_send() -> None:
    """Increments carry their rounding remainder: over 2000 samples the decoded sums stay within one
    count of the sums sent (rates would be within half a count each)."""
    p = load_serial_profile("stim300")
    enc, dec = SerialEncoder(p), SerialDecoder(p)
    rng = np.random.default_rng(11)
    T = p.period_s
    sent_g, sent_a, got_g, got_a = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for k in range(2000):
        w = rng.normal(0.0, 0.01, 3) * T  # rad a sample (a pad's rates)
        f = (np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.05, 3)) * T  # m/s a sample
        sent_g, sent_a = sent_g + w, sent_a + f
        (r,) = dec.feed(enc.datagram(w, f), k * T)
        got_g, got_a = got_g + r.gyro, got_a + r.accel
    assert np.abs(got_g - sent_g).max() <= p.gyro.to_si
    assert np.abs(got_a - sent_a).max() <= p.accel.to_si
    assert enc.saturated == 0 and dec.counts["datagrams"] == 2000


@pytest.mark.parametrize("name", ["stim300", "kvh-1750"])
def test_datagrams_at_once_are_the_datagrams_one_by_one(name: str) -> None:
    """The emulator's batch (a chunk of samples at once) makes the bytes that one call a sample makes,
    the remainder carried across chunks; the decoder's batch reads them as one datagram at a time does:
    the same readings (to the bit) and counts, also with invalid and warning status bits, a reading
    beyond the limits and (KVH, float32) a NaN among them."""
    p = load_serial_profile(name)
    rng = np.random.default_rng(21)
    n = 3000
    T = p.period_s
    g = rng.normal(0.0, 0.01, (n, 3)) * T
    a = (np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.05, (n, 3))) * T
    if p.gyro.quantity == "rate":
        g = g / T
    bad = rng.uniform(size=n) < 0.02
    one, many = SerialEncoder(p), SerialEncoder(p)
    singles = [one.datagram(g[k], a[k], invalid=bool(bad[k])) for k in range(n)]
    chunked: list[bytes] = []
    k = 0
    while k < n:
        m = int(rng.integers(1, 300))
        chunked += many.datagrams(g[k : k + m], a[k : k + m], invalid=bad[k : k + m])
        k += m
    assert chunked == singles
    lay = p.layout
    stream = list(singles)
    for j in rng.choice(n, 40, replace=False):  # status words with warning or invalid bits; values beyond
        values = lay.unpack_unchecked(stream[j])
        st = p.gyro_status or ""
        values[st] = int(values[st]) | int(rng.choice([p.warning_bits or 0, p.invalid_bits or 0]))
        field = p.accel.signals[2].signal
        values[field] = float("nan") if lay.fields[0].type == "float32" and j % 2 else values[field] * 40
        stream[j] = lay.pack(values)
    scalar, batch = SerialDecoder(p), SerialDecoder(p)
    r1 = [r for d in stream for r in scalar.feed(d, 1.0)]  # one datagram a read: the scalar path
    r2 = batch.feed(b"".join(stream), 1.0)
    assert len(r1) == len(r2) > n * 0.95 and scalar.counts == batch.counts, (scalar.counts, batch.counts)
    assert batch.counts["beyond_limits"] > 0 and batch.counts["invalid_status"] > 0
    for x, y in zip(r1, r2, strict=True):
        assert x.counter == y.counter and x.arrival_s == y.arrival_s
        for u, w in ((x.gyro, y.gyro), (x.accel, y.accel)):
            assert (u is None) == (w is None)
            if u is not None:
                np.testing.assert_array_equal(u, w)


def _false_sync_value(p: SerialProfile) -> dict[str, Any]:
    """A raw value for the datagram's first measurement field whose bytes are the header's (a false
    sync inside a good payload)."""
    import struct

    f = next(f for f in p.layout.fields if f.size >= 3 and f.name != p.counter_field)
    raw = (p.layout.header * 4)[: f.size]
    if f.type in ("float32", "float64"):
        return {
            f.name: struct.unpack(
                (">" if f.order == "big" else "<") + f.type[5:].replace("32", "f").replace("64", "d"), raw
            )[0]
        }
    return {f.name: int.from_bytes(raw, f.order, signed=f.type.startswith("int"))}


def _noisy_stream(n_datagrams: int, seed: int, name: str = "stim300") -> tuple[bytes, list[bytes], int]:
    """Good datagrams of profile ``name`` with, between them, random noise, corrupted copies (a byte
    flipped), cut ones (the first part only), runs of false headers, and good datagrams with the header's
    bytes inside their payload behind a cut one; returns the stream, the good datagrams in order and
    how many bytes of noise were put in."""
    p = load_serial_profile(name)
    enc = SerialEncoder(p)
    rng = np.random.default_rng(seed)
    hdr = p.layout.header
    out, good, noise = bytearray(), [], 0
    for _ in range(n_datagrams):
        extra = {"latency_us": int(rng.integers(0, 1000))} if "latency_us" in enc._fields else {}
        dg = enc.datagram(rng.normal(0, 1e-6, 3), rng.normal(0, 1e-4, 3), **extra)
        kind = rng.integers(0, 7)
        junk = b""
        if kind == 1:
            junk = rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8).tobytes()
        elif kind == 2:
            bad = bytearray(dg)
            bad[int(rng.integers(1, len(bad)))] ^= 1 << int(rng.integers(0, 8))
            junk = bytes(bad)
        elif kind == 3:
            junk = dg[: int(rng.integers(1, len(dg)))]
        elif kind == 4:
            junk = hdr * int(rng.integers(1, 40))
        elif kind == 5:  # (cut inside its fields: a cut ending in the checksum could complete by chance)
            junk = dg[: int(rng.integers(1, p.layout.body_length - 4))]
            dg = p.layout.pack(p.layout.unpack_unchecked(dg) | _false_sync_value(p))
            assert hdr in dg[len(hdr) :], dg.hex()
        out += junk
        noise += len(junk)
        out += dg
        good.append(dg)
    return bytes(out), good, noise


def _frame_in_reads(stream: bytes, seed: int, name: str = "stim300") -> tuple[list[bytes], DatagramFramer]:
    fr = DatagramFramer(load_serial_profile(name).layout)
    rng = np.random.default_rng(seed)
    got: list[bytes] = []
    i, biggest = 0, 0
    while i < len(stream):
        n = int(rng.integers(1, 200))  # what a port's read returns: any number of bytes
        got += [d for d, _ in fr.feed(stream[i : i + n], 0.0)]
        biggest = max(biggest, len(fr._buf))
        i += n
    fr.flush()
    longest = fr.layout.length if name != "xsens-xbus" else 7 + xbus.MAX_EXTENDED  # (a false length's wait)
    assert biggest < longest + 200, "memory bounded: at most a datagram and a read held"
    return got, fr


@pytest.mark.parametrize("name", SERIAL_SHIPPED)
def test_every_good_datagram_around_noise_is_found_and_every_byte_counted(name: str) -> None:
    """10^5 bytes of datagrams and noise (random bytes, flipped bits, cut datagrams, runs of the header,
    headers inside good payloads) read in random pieces: every good datagram is found, in order, none
    invented; the noise bytes are all counted (a flipped datagram is noise unless its flip left it
    valid: a CRC-32 and a one-byte flip never do, nor an 8-bit sum)."""
    stream, good, noise = _noisy_stream(2000, seed=5, name=name)
    got, fr = _frame_in_reads(stream, seed=6, name=name)
    assert got == good
    assert fr.counts["noise_bytes"] == noise and fr.counts["datagrams"] == len(good)
    assert fr.counts["bad_checksum"] + fr.counts["false_sync"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", SERIAL_SHIPPED)
def test_a_million_noisy_bytes_into_the_framer(name: str) -> None:
    stream, good, noise = _noisy_stream(20_000, seed=7, name=name)
    assert len(stream) > 1_000_000
    got, fr = _frame_in_reads(stream, seed=8, name=name)
    assert got == good and fr.counts["noise_bytes"] == noise


@pytest.mark.parametrize("name", SERIAL_SHIPPED)
def test_the_framer_resynchronises_within_one_datagram_after_noise(name: str) -> None:
    """After noise that ends anywhere (also inside what looks like a header), the first datagram that
    begins after it is the first one found."""
    p = load_serial_profile(name)
    enc = SerialEncoder(p)
    rng = np.random.default_rng(9)
    for trial in range(200):
        noise = rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8).tobytes()
        if trial % 2:
            noise += p.layout.header[: int(rng.integers(1, len(p.layout.header) + 1))]
        dgs = [enc.datagram(np.zeros(3), np.zeros(3)) for _ in range(3)]
        fr = DatagramFramer(p.layout)
        got = [d for d, _ in fr.feed(noise + b"".join(dgs), 0.0)]
        assert got == dgs, trial


def test_a_layout_checks_its_arguments_and_says_what_came() -> None:
    lay = Layout(b"\xfa\xff", (Field("a", "uint16", "little"), Field("b", "float32")), Checksum("sum8", start=1))
    raw = lay.pack({"a": 513, "b": 1.5})
    assert raw[2:4] == b"\x01\x02" and sum(raw[1:]) % 256 == 0
    assert lay.unpack(raw) == {"a": 513, "b": 1.5}
    from sdins.protocol.errors import DecodeError

    with pytest.raises(DecodeError, match="expected sum8 0x"):
        lay.unpack(raw[:-1] + bytes([raw[-1] ^ 1]))
    with pytest.raises(DecodeError, match="expected a datagram of 9 bytes, got 8"):
        lay.unpack(raw[:-1])
    with pytest.raises(ValueError, match=r"outside 0\.\.65535"):
        lay.pack({"a": -1, "b": 0.0})
    with pytest.raises(ValueError, match="type must be one of"):
        Field("x", "int12")
    only_b = lay.reader(["b"])  # (a decoder's: the fields it uses, no other read)
    assert only_b.names == ("b",) and only_b.one(raw) == {"b": 1.5}
    np.testing.assert_array_equal(only_b.many(np.frombuffer(raw * 2, np.uint8).reshape(2, -1))["b"], [1.5, 1.5])
    with pytest.raises(ValueError, match=r"no field \['c'\] in this layout; expected one of \['a', 'b'\]"):
        lay.reader(["a", "c"])


def test_a_bad_serial_profile_is_refused_naming_the_key(tmp_path: Path) -> None:
    import tomllib

    text = load_serial_profile("stim300").path.read_text()
    good = tomllib.loads(text)
    with pytest.raises(ValueError, match="unknown key\\(s\\) bauds; expected some of"):
        serial_profile_from_mapping({**good, "bauds": 1}, name="x", path=tmp_path / "x.toml")
    with pytest.raises(ValueError, match="carries 11520 bytes/s, but 38-byte datagrams at 2000 Hz need 76000"):
        serial_profile_from_mapping({**good, "baud": 115200}, name="x", path=tmp_path / "x.toml")
    bad = {**good, "datagram": {**good["datagram"], "fields": [["gyro_x", "int12"]]}}
    with pytest.raises(ValueError, match="fields\\[0\\] must be \\[name, type"):
        serial_profile_from_mapping(bad, name="x", path=tmp_path / "x.toml")
    bad = {**good, "gyro": {**good["gyro"], "fields": ["gyro_x", "gyro_y", "nope"]}}
    with pytest.raises(ValueError, match="\\[gyro\\] fields must name three"):
        serial_profile_from_mapping(bad, name="x", path=tmp_path / "x.toml")


def test_stim300_readings_take_the_feed_samplers_path_and_drops_are_counted_exactly() -> None:
    """A serial profile carries what the feed sampler reads: 5000 datagrams at 500 Hz (counter step 4),
    1 % dropped, read 0..1 ms late: every slot is filled, exactly the dropped samples are lost and
    imputed, nothing invented."""
    from sdins.filter_service.feed import FeedSampler

    p = with_rate(load_serial_profile("stim300"), 500.0)
    enc, dec, sampler = SerialEncoder(p), SerialDecoder(p), FeedSampler(p)
    rng = np.random.default_rng(1)
    T, dropped, samples = p.period_s, 0, []
    for k in range(5000):
        dg = enc.datagram(np.array([1e-5, 0.0, 0.0]) * T, np.array([0.0, 0.0, 9.8]) * T)
        if 10 < k < 4990 and rng.uniform() < 0.01:
            dropped += 1
            continue
        for r in dec.feed(dg, (k + 1) * T + rng.uniform(0.0, 1e-3)):
            samples += sampler.add(r)
    samples += sampler.flush()
    assert sampler.next_index == 5000 and sum(s.span for s in samples) == 5000
    assert sampler.stats["lost"] == dropped > 20, sampler.stats


def test_xbus_messages_frame_and_check_as_the_protocol_document_writes_them() -> None:
    """MT0101P's examples: GoToConfig is FA FF 30 00 D1 and GoToMeasurement FA FF 10 00 F1 (the
    checksum makes the sum after the preamble zero); an MTData2 with a PacketCounter (XDI 0x1020, 2
    bytes) and an extended-length message round-trip through the framer, between noise."""
    assert xbus.message(xbus.MID_GOTO_CONFIG, b"") == bytes.fromhex("faff3000d1")
    assert xbus.message(xbus.MID_GOTO_MEASUREMENT, b"") == bytes.fromhex("faff1000f1")
    counter = xbus.message(xbus.MID_MTDATA2, xbus.mtdata2([(xbus.XDI["PacketCounter"], (513).to_bytes(2, "big"))]))
    assert counter == bytes(
        [0xFA, 0xFF, 0x36, 5, 0x10, 0x20, 2, 0x02, 0x01, (-(0xFF + 0x36 + 5 + 0x30 + 2 + 3)) & 0xFF]
    )
    long = xbus.message(xbus.MID_MTDATA2, xbus.mtdata2([(0x4010, bytes(255))] * 2))
    assert long[3] == 0xFF and int.from_bytes(long[4:6], "big") == 2 * 258
    fr = DatagramFramer(xbus.XbusFraming())
    stream = b"\xfa\xff\xff\xff\xff" + counter + b"\xfa\x00" + long + counter[:-1] + b"\x00" + counter
    got = [d for d, _ in fr.feed(stream, 0.0)]
    assert got == [counter, long, counter]
    mid, data = xbus.data_of(long)
    assert mid == 0x36 and [x for x, _ in xbus.items(data)] == [0x4010, 0x4010]
    with pytest.raises(ValueError, match="runs past"):
        xbus.items(b"\x10\x20\x05\x00")


def _xbus_mtdata2(items: list[tuple[int, bytes]], mid: int = 0x36) -> bytes:
    """An Xbus message written out from MT0101P's tables, apart from :mod:`sdins.protocol.serial.xbus`:
    FA, BID FF, MID, LEN, then per item its XDI (2 bytes, MSB first), a size byte and the data, then
    the byte that makes the sum of everything after the preamble zero."""
    data = b"".join(xdi.to_bytes(2, "big") + bytes([len(d)]) + d for xdi, d in items)
    body = bytes([0xFF, mid, len(data)]) + data
    return b"\xfa" + body + bytes([(256 - sum(body) % 256) % 256])


def test_an_xbus_mtdata2_message_from_the_protocol_tables_decodes_to_its_values() -> None:
    """MT0101P: PacketCounter (0x1020, uint16), SampleTimeFine (0x1060, uint32, 100 us), DeltaQ (0x8030:
    float32, ENU; w, x, y, z), DeltaV (0x4010, float32 m/s), StatusWord (0xE020, uint32), big-endian.
    The items in another order, or with an item the profile does not read, decode the same; DeltaQ in
    NED (0x8034), a GoToConfig acknowledgement (MID 0x31) and a clipped gyroscope (StatusWord bit 11) are
    each counted and give no reading; a quaternion far from unit norm is a bad value (the velocity of
    its message is kept)."""
    import math
    import struct

    p = load_serial_profile("xsens-xbus")
    half = 0.5 * 3e-5  # a rotation of 3e-5 rad about z in this sample
    dq = struct.pack(">4f", math.cos(half), 0.0, 0.0, math.sin(half))
    dv = struct.pack(">3f", 0.001, -0.002, 0.0980665)
    items = [
        (0x1020, (4660).to_bytes(2, "big")),
        (0x1060, (123456).to_bytes(4, "big")),
        (0x8030, dq),
        (0x4010, dv),
        (0xE020, (0x00000001).to_bytes(4, "big")),  # bit 0: the self-test passed
    ]
    raw = _xbus_mtdata2(items)
    assert len(raw) == p.layout.length == 58 and raw[:4] == bytes([0xFA, 0xFF, 0x36, 53])
    assert p.layout.unpack(raw)["sample_time_fine"] == 123456
    dec = SerialDecoder(p)
    (r,) = dec.feed(raw, 2.0)
    assert r.counter == 4660 and r.gyro is not None and r.accel is not None
    np.testing.assert_allclose(r.gyro, [0.0, 0.0, 3e-5], rtol=1e-6, atol=1e-12)  # (float32's rounding of sin)
    np.testing.assert_array_equal(r.accel, np.array(struct.unpack(">3f", dv)))
    other = [items[3], items[0], (0x0810, struct.pack(">f", 21.5)), items[2], items[4], items[1]]  # + Temperature
    (r2,) = dec.feed(_xbus_mtdata2(other), 2.01)
    np.testing.assert_array_equal(r2.gyro, r.gyro)
    np.testing.assert_array_equal(r2.accel, r.accel)
    ned = [(0x8034, dq) if x == 0x8030 else (x, d) for x, d in items]
    clipped = [(0xE020, (1 << 11).to_bytes(4, "big")) if x == 0xE020 else (x, d) for x, d in items]
    not_unit = [(0x8030, struct.pack(">4f", 0.9, 0.0, 0.0, 0.0)) if x == 0x8030 else (x, d) for x, d in items]
    stream = _xbus_mtdata2(ned) + _xbus_mtdata2([], mid=0x31) + _xbus_mtdata2(clipped) + _xbus_mtdata2(not_unit)
    (r3,) = dec.feed(stream, 2.02)  # (the bad quaternion's message: its velocity is kept)
    assert r3.gyro is None and r3.accel is not None
    c = dec.counts
    assert (c["missing_item"], c["other_message"], c["bad_value"], c["datagrams"]) == (1, 1, 1, 6), c
    assert c["invalid_status"] == 2  # (the clipped sample: both groups read the one status word)
    from sdins.protocol.errors import DecodeError

    with pytest.raises(DecodeError, match="expected item DeltaQ as XDI 0x8030 \\(float32, ENU\\), it came as 0x8034"):
        p.layout.unpack(_xbus_mtdata2(ned))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"items": [["PacketCounter"], ["Orientation"]]}, "items\\[1\\]: MTData2 item must be one of PacketCounter"),
        ({"frame": "XYZ"}, "frame must be one of ENU, NED, NWU, got 'XYZ'"),
        ({"items": [["DeltaQ", "fp1632"]]}, "precision must be one of float32, fp1220, float64, got 'fp1632'"),
        ({"items": [["PacketCounter"], ["DeltaV"]]}, "\\[gyro\\] fields must name four \\(w, x, y, z\\)"),
        ({"format": "mip"}, "format must be one of xbus, got 'mip'"),
        ({"header": [0xFA]}, "unknown key\\(s\\) header; expected some of format, frame, items"),
    ],
)
def test_a_bad_xbus_profile_is_refused_naming_the_key(change: dict[str, Any], message: str, tmp_path: Path) -> None:
    import tomllib

    good = tomllib.loads(load_serial_profile("xsens-xbus").path.read_text())
    bad = {**good, "datagram": {**good["datagram"], **change}}
    with pytest.raises(ValueError, match=message):
        serial_profile_from_mapping(bad, name="x", path=tmp_path / "x.toml")


def test_the_emulators_xbus_messages_decode_to_what_it_meant_to_send() -> None:
    """The emulator's DeltaQ (from the sample's rotation vector) and DeltaV, float32: each decodes to
    what was sent within float32's rounding; the packet counter and the sample time step by one
    sample (100 Hz: 100 ticks of 100 us)."""
    p = load_serial_profile("xsens-xbus")
    enc, dec = SerialEncoder(p), SerialDecoder(p)
    rng = np.random.default_rng(12)
    for k in range(500):
        w = rng.normal(0.0, 0.01, 3) * p.period_s
        f = (np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.05, 3)) * p.period_s
        raw = enc.datagram(w, f)
        assert p.layout.unpack(raw)["sample_time_fine"] == 100 * k
        (r,) = dec.feed(raw, k * p.period_s)
        assert r.counter == k
        np.testing.assert_allclose(r.gyro, w, rtol=0, atol=1e-7 * np.abs(w).max() + 1e-12)  # (float32: 2^-23)
        np.testing.assert_allclose(r.accel, f, rtol=2.0**-23)


def test_the_docs_serial_example_runs_as_written() -> None:
    """docs/feeds.md's Python example of the serial decoder, run as written: 1 g over 0.5 ms reads
    4.9 mm/s on z, to one count (2^-22 m/s), with the sample counter 0."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "feeds.md").read_text(encoding="utf-8")
    section = text[text.index("In Python the decoder takes the bytes") :]
    code = section[section.index("```python\n") + len("```python\n") :]
    ns: dict[str, object] = {}
    exec(compile(code[: code.index("```")], "docs/feeds.md", "exec"), ns)
    from sdins.protocol.feeds import Reading

    reading = ns["reading"]
    assert isinstance(reading, Reading) and reading.counter == 0 and reading.accel is not None
    assert abs(reading.accel[2] - 9.80665 * 5e-4) <= 2.0**-22


def test_a_nan_is_refused_both_ways(tmp_path: Path) -> None:
    """A user's profile with float32 fields: a datagram carrying a NaN is counted beyond limits and
    gives no reading (the good one after it does); the encoder refuses a NaN with a clear error."""
    import struct
    import tomllib

    good = tomllib.loads(load_serial_profile("stim300").path.read_text())
    floats = [[n, "float32"] if t == "int24" else [n, t] for n, t in good["datagram"]["fields"]]
    data = {**good, "datagram": {**good["datagram"], "fields": floats}, "rate_hz": 125}
    data["gyro"] = {**good["gyro"], "unit": "rad", "per_count": 1.0}
    data["accel"] = {**good["accel"], "per_count": 1.0}
    with pytest.raises(ValueError, match=r"\[gyro\] resolution is needed for float fields"):
        serial_profile_from_mapping(data, name="floaty", path=tmp_path / "floaty.toml")
    data["gyro"]["resolution"] = data["accel"]["resolution"] = 2.0**-30
    p = serial_profile_from_mapping(data, name="floaty", path=tmp_path / "floaty.toml")
    enc, dec = SerialEncoder(p), SerialDecoder(p)
    with pytest.raises(ValueError, match="gyro must be three finite numbers"):
        enc.datagram(np.array([np.nan, 0.0, 0.0]), np.zeros(3))
    values = {f.name: 0 for f in p.layout.fields} | {"gyro_x": float("nan"), "acc_z": 0.08}
    nan_dg = p.layout.pack(values)
    assert struct.unpack(">f", nan_dg[1:5])[0] != struct.unpack(">f", nan_dg[1:5])[0]  # the NaN went out
    got = dec.feed(nan_dg + enc.datagram(np.zeros(3), np.array([0.0, 0.0, 0.08])), 0.0)
    assert len(got) == 1 and got[0].gyro is not None and np.all(np.isfinite(got[0].gyro))
    assert dec.counts["beyond_limits"] == 1 and dec.counts["datagrams"] == 2
