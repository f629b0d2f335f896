"""The reel's line protocol: exact lines, checksums, garbage and arbitrary chunking."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tc_robot.core.tether_proto import TetherParser, TetherReading, encode_tether_line, seq_gap

SETTINGS = settings(derandomize=True, max_examples=150, deadline=None)


def test_exact_line_and_checksum():
    line = encode_tether_line(TetherReading(65535, 1234, None, "OVER"))
    assert line == b"$TETH,65535,1234,,OVER*37\r\n"
    body = line[1 : line.index(b"*")]
    x = 0
    for b in body:
        x ^= b
    assert line[-4:-2] == f"{x:02X}".encode()
    line = encode_tether_line(TetherReading(0, 0, 4095, "OK"), ticks_per_rev=4096)
    assert line.startswith(b"$TETH,0,0,4095,OK*")


def test_encode_range_checks():
    for reading, field in [
        (TetherReading(65536, 0, None, "OK"), "seq"),
        (TetherReading(0, -1, None, "OK"), "payout_ticks"),
        (TetherReading(0, 0, 4096, "OK"), "bearing_ticks"),
        (TetherReading(0, 0, None, "SLACK"), "status"),
    ]:
        with pytest.raises(ValueError, match=field):
            encode_tether_line(reading, ticks_per_rev=4096)


def test_parse_with_garbage_bad_checksum_and_malformed():
    good = encode_tether_line(TetherReading(7, 2000, 1024, "OK"))
    bad = bytearray(encode_tether_line(TetherReading(8, 2001, 1024, "OK")))
    bad[8] ^= 0x01  # payout digit corrupted, checksum now wrong
    truncated = encode_tether_line(TetherReading(9, 5, None, "FAULT"))[:12]
    out_of_range = b"$TETH,1,2,5000,OK*" + b"%02X\r\n" % _xor(b"TETH,1,2,5000,OK")
    p = TetherParser(ticks_per_rev=4096)
    data = b"\x00noise" + good + bytes(bad) + truncated + good + out_of_range + b"tail"
    readings = p.feed(data, t=3.5)
    assert readings == [TetherReading(7, 2000, 1024, "OK", 3.5)] * 2
    s = p.stats
    assert (s.good, s.bad_checksums, s.malformed) == (2, 1, 2)
    assert s.skipped_bytes == len(data) - 2 * len(good)


def _xor(body: bytes) -> int:
    x = 0
    for b in body:
        x ^= b
    return x


def test_bare_newline_and_lower_case_hex_accepted():
    line = b"$TETH,1,2,,OK*" + (b"%02x" % _xor(b"TETH,1,2,,OK")) + b"\n"
    assert TetherParser().feed(line) == [TetherReading(1, 2, None, "OK")]


def test_seq_gap_wraps():
    assert seq_gap(0, 65535) == 0 and seq_gap(5, 3) == 1 and seq_gap(1, 65534) == 2


readings = st.builds(
    TetherReading,
    st.integers(0, 65535),
    st.integers(0, 10**7),
    st.one_of(st.none(), st.integers(0, 4095)),
    st.sampled_from(["OK", "OVER", "FAULT"]),
)


@SETTINGS
@given(st.lists(st.tuples(readings, st.binary(max_size=40)), max_size=15), st.lists(st.integers(0, 2000)))
def test_every_line_recovered_through_garbage_and_any_split(items, cuts):
    data = b"".join(g.replace(b"$", b"") + encode_tether_line(r) for r, g in items)
    p = TetherParser(ticks_per_rev=4096)
    got = []
    prev = 0
    for c in sorted({min(c, len(data)) for c in cuts}) + [len(data)]:
        got += p.feed(data[prev:c], t=0.0)
        prev = c
    assert got == [r for r, _ in items]
    assert p.stats.good == len(items)


@SETTINGS
@given(st.binary(max_size=2000))
def test_garbage_never_raises(data):
    p = TetherParser(ticks_per_rev=4096)
    for k in range(0, len(data), 37):
        for r in p.feed(data[k : k + 37]):
            assert r.status in ("OK", "OVER", "FAULT") and 0 <= r.seq <= 65535
