"""Sensor packet table and frame decoding on real bytes."""

from __future__ import annotations

import pytest

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.frames import SensorFrame, decode_packets
from tc_robot.core.oi.stream import StreamParser, encode_stream_frame


def test_spec_stream_example_decodes():
    # Create 2 OI spec p22: Stream [148][2][29][13] -> 19 5 29 2 25 13 0 163
    frames = StreamParser(expected_ids=[29, 13]).feed(bytes([19, 5, 29, 2, 25, 13, 0, 163]))
    assert len(frames) == 1
    assert frames[0].values == {29: 2 * 256 + 25, 13: 0}
    assert frames[0].offset == 0


def test_roomba500_document_checksum_is_rejected():
    # The 500 document's example ends in 182 (header excluded); the robots include the header.
    p = StreamParser(expected_ids=[29, 13])
    assert p.feed(bytes([19, 5, 29, 2, 25, 13, 0, 182])) == []
    assert p.stats.bad_checksums == 1


def test_packet_table_covers_7_to_58_and_groups():
    assert sorted(P.PACKETS) == list(range(7, 59))
    assert sorted(P.GROUPS) == [0, 1, 2, 3, 4, 5, 6, 100, 101, 106, 107]


SPEC_GROUP_SIZES = {0: 26, 1: 10, 2: 6, 3: 10, 4: 14, 5: 12, 6: 52, 100: 80, 101: 28, 106: 12, 107: 9}


@pytest.mark.parametrize("group,size", sorted(SPEC_GROUP_SIZES.items()))
def test_group_sizes_match_spec_and_sum_of_members(group, size):
    assert P.packet_size(group) == size
    assert sum(P.packet_size(m) for m in P.GROUPS[group]) == size


def test_sizes_of_odd_packets():
    assert P.packet_size(32) == 1 and P.packet_size(33) == 2  # pycreate2 gets these wrong
    assert P.packet_size(24) == 1 and P.packet_size(45) == 1 and P.packet_size(58) == 1


@pytest.mark.parametrize(
    "pid,data,value",
    [
        (23, b"\xfe\x0c", -500),  # current: negative = discharging
        (22, b"\x3a\x98", 15000),  # voltage unsigned
        (24, b"\xe2", -30),  # temperature signed byte
        (43, b"\xff\xff", -1),  # encoders signed per the Create 2 spec
        (44, b"\x80\x00", -32768),
        (19, b"\xff\x9c", -100),
        (20, b"\x00\x5a", 90),
        (25, b"\xff\xff", 65535),
        (46, b"\x0f\xff", 4095),
    ],
)
def test_signedness(pid, data, value):
    assert P.decode_value(pid, data) == value
    assert P.encode_value(pid, value) == data


def test_encode_value_range_checks():
    with pytest.raises(ValueError, match="value"):
        P.encode_value(7, 256)
    with pytest.raises(ValueError, match="value"):
        P.encode_value(23, 40000)
    with pytest.raises(ValueError, match="value"):
        P.encode_value(22, -1)
    with pytest.raises(ValueError, match="packet_id"):
        P.encode_value(100, 0)  # a group has no single value


def test_bump_bits_not_swapped():
    right = SensorFrame({7: 0x01})
    left = SensorFrame({7: 0x02})
    assert right.bump_right is True and right.bump_left is False
    assert left.bump_left is True and left.bump_right is False
    drops = SensorFrame({7: 0x04 | 0x08 | 0x10})
    assert drops.wheel_drop_right and drops.wheel_drop_left and drops.caster_drop
    assert not drops.bump_left and not drops.bump_right


def test_light_bumper_order_and_absent_fields():
    f = SensorFrame({45: 0b100001, 46: 1, 47: 2, 48: 3, 49: 4, 50: 5, 51: 6})
    assert f.light_bumper == (True, False, False, False, False, True)
    assert f.light_bump_signals == (1, 2, 3, 4, 5, 6)
    assert f.encoder_left is None and f.bump_left is None and f.stasis is None


def _values(seed: int, ids) -> dict[int, int]:
    import numpy as np

    rng = np.random.default_rng(seed)
    return {i: int(rng.integers(P.PACKETS[i].lo, P.PACKETS[i].hi + 1)) for i in P.expand(ids)}


@pytest.mark.parametrize("pid", sorted(P.PACKETS) + sorted(P.GROUPS))
def test_every_packet_and_group_round_trips_through_a_stream_frame(pid):
    values = _values(pid, [pid])
    frame = encode_stream_frame([pid], values)
    assert frame[0] == 19 and frame[1] == len(frame) - 3 and sum(frame) % 256 == 0
    got = StreamParser(expected_ids=[pid]).feed(frame)
    assert len(got) == 1 and got[0].values == values
    got = StreamParser().feed(frame)  # id-walking mode finds the same
    assert len(got) == 1 and got[0].values == values


def test_decode_packets_for_sensors_and_query_list_replies():
    # Query List [149][2][7][43]: reply is the 1 + 2 data bytes, no ids
    assert decode_packets([7, 43], b"\x02\x01\x00") == {7: 2, 43: 256}
    values = _values(1, [6])
    data = b"".join(P.encode_value(i, values[i]) for i in P.GROUPS[6])
    assert len(data) == 52
    assert decode_packets([6], data) == values
    with pytest.raises(ValueError, match="data"):
        decode_packets([7, 43], b"\x02\x01")
