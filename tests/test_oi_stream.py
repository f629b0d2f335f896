"""StreamParser on hostile input: garbage, arbitrary splits, dropped and flipped bytes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.stream import StreamParser, encode_stream_frame, frame_length
from tc_robot.core.profiles import load_profile

CREATE2_IDS = load_profile("create2").stream_packets
SETTINGS = settings(derandomize=True, max_examples=150, deadline=None)


def random_values(seed: int, ids) -> dict[int, int]:
    rng = np.random.default_rng(seed)
    return {i: int(rng.integers(P.PACKETS[i].lo, P.PACKETS[i].hi + 1)) for i in P.expand(ids)}


def frame(seed: int, ids=CREATE2_IDS) -> tuple[bytes, dict[int, int]]:
    values = random_values(seed, ids)
    return encode_stream_frame(ids, values), values


def feed_in_chunks(parser: StreamParser, data: bytes, cuts: list[int]):
    frames = []
    prev = 0
    for c in sorted({min(c, len(data)) for c in cuts}) + [len(data)]:
        frames += parser.feed(data[prev:c], t=float(c))
        prev = c
    return frames


def accounted(parser: StreamParser, frames, total: int) -> None:
    s = parser.stats
    assert s.frames == len(frames)
    assert sum(frame_length(parser.expected_ids) for _ in frames) + s.skipped_bytes + parser.pending == total
    assert s.bad_checksums <= s.resyncs


# segments: ("g", garbage bytes) or ("f", seed of a frame)
segments = st.lists(
    st.one_of(
        st.tuples(st.just("g"), st.binary(min_size=1, max_size=120)),
        st.tuples(st.just("f"), st.integers(0, 2**32 - 1)),
    ),
    max_size=12,
)


def build(segs) -> tuple[bytes, list[tuple[int, dict[int, int]]]]:
    out = bytearray()
    truth = []
    for kind, x in segs:
        if kind == "g":
            out += x
        else:
            data, values = frame(x)
            truth.append((len(out), values))
            out += data
    return bytes(out), truth


@SETTINGS
@given(segments, st.lists(st.integers(0, 2000), max_size=20))
def test_every_intact_frame_in_garbage_is_recovered_at_its_offset(segs, cuts):
    data, truth = build(segs)
    parser = StreamParser(expected_ids=CREATE2_IDS)
    frames = feed_in_chunks(parser, data, cuts)
    got = {(f.offset, tuple(f.values.items())) for f in frames}
    for offset, values in truth:
        assert (offset, tuple(values.items())) in got
    accounted(parser, frames, len(data))


@SETTINGS
@given(segments, st.lists(st.integers(0, 2000), max_size=20))
def test_split_points_do_not_change_the_result(segs, cuts):
    data, _ = build(segs)
    whole = StreamParser(expected_ids=CREATE2_IDS)
    a = whole.feed(data)
    split = StreamParser(expected_ids=CREATE2_IDS)
    b = feed_in_chunks(split, data, cuts)
    assert [(f.offset, f.values) for f in a] == [(f.offset, f.values) for f in b]
    assert whole.stats == split.stats


@SETTINGS
@given(st.binary(max_size=3000), st.lists(st.integers(0, 3000), max_size=30))
def test_random_garbage_never_raises_in_either_mode(data, cuts):
    expected = StreamParser(expected_ids=CREATE2_IDS)
    frames = feed_in_chunks(expected, data, cuts)
    accounted(expected, frames, len(data))
    known = StreamParser()
    frames = feed_in_chunks(known, data, cuts) + known.finish()
    assert known.pending == 0 and known.stats.frames == len(frames)
    for f in frames:  # anything accepted really is a checksummed frame at that offset
        body = data[f.offset : f.offset + data[f.offset + 1] + 3]
        assert body[0] == 19 and sum(body) % 256 == 0


@SETTINGS
@given(
    st.integers(1, 12),
    st.lists(
        st.tuples(st.sampled_from(["drop", "flip"]), st.integers(0, 10**6), st.integers(1, 255)), max_size=6
    ),
    st.lists(st.integers(0, 2000), max_size=10),
)
def test_dropped_and_flipped_bytes_lose_only_the_frames_they_touch(n, damage, cuts):
    frames = [frame(1000 + k) for k in range(n)]
    data = bytearray(b"".join(f for f, _ in frames))
    length = len(frames[0][0])
    # track each byte's origin frame so offsets after drops are known
    origin = [k for k in range(n) for _ in range(length)]
    touched = set()
    for kind, pos, xor in damage:
        if not data:
            break
        p = pos % len(data)
        touched.add(origin[p])
        if kind == "drop":
            del data[p]
            del origin[p]
        else:
            data[p] ^= xor
    parser = StreamParser(expected_ids=CREATE2_IDS)
    got = feed_in_chunks(parser, bytes(data), cuts)
    found = {(f.offset, tuple(f.values.items())) for f in got}
    for k, (_, values) in enumerate(frames):
        if k not in touched:
            assert (origin.index(k), tuple(values.items())) in found
    accounted(parser, got, len(data))


def test_false_header_inside_buffer_does_not_hide_the_next_frame():
    good, values = frame(7)
    # a truncated frame (its header and N are right) runs into a complete one
    data = good[:10] + good
    parser = StreamParser(expected_ids=CREATE2_IDS)
    frames = parser.feed(data)
    assert [(f.offset, f.values) for f in frames] == [(10, values)]
    assert parser.stats.resyncs >= 1 and parser.stats.skipped_bytes == 10


def test_data_bytes_equal_to_19_and_bad_checksum_counting():
    ids = [29, 13]
    f1 = encode_stream_frame(ids, {29: 19 * 256 + 19, 13: 1})
    bad = bytearray(f1)
    bad[-1] ^= 0x01
    parser = StreamParser(expected_ids=ids)
    frames = parser.feed(bytes(bad) + f1 + f1)
    assert [f.offset for f in frames] == [8, 16]
    assert all(f.values == {29: 19 * 256 + 19, 13: 1} for f in frames)
    s = parser.stats
    assert s.frames == 2 and s.bad_checksums == 1 and s.skipped_bytes == 8


def test_frame_waits_for_its_last_byte_then_reports_the_time_it_completed():
    data, values = frame(3)
    parser = StreamParser(expected_ids=CREATE2_IDS)
    assert parser.feed(data[:-1], t=1.0) == []
    (f,) = parser.feed(data[-1:], t=2.0)
    assert f.t == 2.0 and f.values == values and f.offset == 0


def test_byte_at_a_time_equals_whole():
    data = b"\x13\x13\x00" + frame(1)[0] + b"\x13" + frame(2)[0]
    for make in (lambda: StreamParser(expected_ids=CREATE2_IDS), StreamParser):
        whole = make().feed(data)
        p = make()
        single = [f for i in range(len(data)) for f in p.feed(data[i : i + 1])]
        assert [(f.offset, f.values) for f in whole] == [(f.offset, f.values) for f in single]
        assert len(whole) == 2


def test_known_ids_mode_checks_the_model_packet_set():
    f43 = encode_stream_frame([7, 43], {7: 1, 43: -5})
    create1 = load_profile("create1")
    assert StreamParser(known_ids=create1.packet_ids).feed(f43) == []  # 43 does not exist on a Create 1
    (f,) = StreamParser().feed(f43)
    assert f.values == {7: 1, 43: -5}
    g100 = encode_stream_frame([100], random_values(5, [100]))
    (f,) = StreamParser().feed(g100)
    assert sorted(f.values) == list(range(7, 59))


def test_finish_settles_a_false_header_near_the_end():
    good, values = frame(9)
    # 19, a large N and the id of group 100 (80 data bytes) swallow the real frame and wait for
    # more; at the end of input the candidate is given up and the frame inside it is found
    data = b"\x13\xfe\x64" + good
    parser = StreamParser()
    assert parser.feed(data) == []
    frames = parser.finish()
    assert [(f.offset, f.values) for f in frames] == [(3, values)]
    assert parser.pending == 0


def test_expected_ids_validated():
    with pytest.raises(ValueError):
        StreamParser(expected_ids=[99])
    with pytest.raises(ValueError):
        StreamParser(expected_ids=[])
