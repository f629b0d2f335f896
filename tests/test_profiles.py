"""Bundled profiles load and fit their stream budget; broken ones are refused with file and field."""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

from tc_robot.core.oi import packets as P
from tc_robot.core.profiles import load_profile, profile_names
from tc_robot.errors import ConfigError


def test_bundled_profiles():
    assert {"create1", "create2", "roomba600", "roomba500"} <= set(profile_names())
    c1, c2, r6 = load_profile("create1"), load_profile("create2"), load_profile("roomba600")
    assert (c1.baud, c1.protocol, c1.odometry, c1.wheel_base_m) == (57600, "v2", "distance_angle", 0.258)
    assert c1.quirks.ir_none_value == 255 and c1.quirks.has_caster_drop and not c1.has_light_bumper
    assert 146 not in c1.opcodes and 146 in c2.opcodes
    assert (c2.baud, c2.protocol, c2.odometry) == (115200, "v3", "encoders")
    assert c2.metres_per_count == pytest.approx(math.pi * 0.072 / 508.8)
    assert c2.stream_budget_bytes == 172 and c1.stream_budget_bytes == 86
    assert r6.quirks.mode_off_by_one is False
    for name in profile_names():
        p = load_profile(name)
        assert p.stream_frame_bytes <= p.stream_budget_bytes
        assert set(P.expand(p.stream_packets)) >= {7, 8, 9, 10, 11, 12, 25, 26, 34, 35}
    assert {43, 44, 45, 46, 51, 58} <= set(c2.stream_members)
    assert {19, 20} <= set(c1.stream_members) and max(c1.stream_members) <= 42


def test_replace_works_for_quirk_switches():
    c2 = load_profile("create2")
    q = dataclasses.replace(c2, quirks=dataclasses.replace(c2.quirks, mode_off_by_one=True))
    assert q.quirks.mode_off_by_one and not c2.quirks.mode_off_by_one


def write_bad(tmp_path, edit, name="bad.toml"):
    text = edit(open(load_profile("create2").source).read())
    path = tmp_path / name
    path.write_text(text)
    return path


def refused(tmp_path, edit, field, reason):
    path = write_bad(tmp_path, edit)
    with pytest.raises(ConfigError) as e:
        load_profile(path)
    assert e.value.field == field
    assert str(e.value).startswith(f"{path}: {field}: ")
    assert re.search(reason, e.value.reason), e.value.reason


def sub(pattern, repl):
    return lambda text: re.sub(pattern, repl, text, count=1, flags=re.M)


def test_unknown_packet(tmp_path):
    edit = sub(r"^stream_packets = \[7,", "stream_packets = [99, 7,")
    refused(tmp_path, edit, "stream_packets[0]", "unknown")


def test_packet_the_model_does_not_have(tmp_path):
    c1 = open(load_profile("create1").source).read()
    path = tmp_path / "c1.toml"
    path.write_text(c1.replace("stream_packets = [7,", "stream_packets = [43, 7,"))
    with pytest.raises(ConfigError, match=r"c1.toml: stream_packets\[0\]: packet 43 does not exist"):
        load_profile(path)


def test_missing_field(tmp_path):
    refused(tmp_path, sub(r"^wheel_base_m = .*$", ""), "geometry.wheel_base_m", "missing")


def test_mistyped_field(tmp_path):
    refused(tmp_path, sub(r"^baud = 115200", 'baud = "fast"'), "baud", "expected an integer")
    edit = sub(r"^has_light_bumper = true", "has_light_bumper = 1")
    refused(tmp_path, edit, "has_light_bumper", "true or false")


def test_unknown_key(tmp_path):
    refused(tmp_path, sub(r"^\[quirks\]", "[quirks]\nsegfaults = true"), "quirks.segfaults", "unknown key")


def test_stream_over_budget(tmp_path):
    # group 100 (80 bytes) on top of the 73-byte set overruns 172 bytes at 115200
    refused(tmp_path, sub(r"^stream_packets = \[7,", "stream_packets = [100, "), "stream_packets", "twice")
    refused(tmp_path, sub(r"^baud = 115200", "baud = 19200"), "stream_packets", r"overruns .* 28 bytes")


def test_odometry_packets_must_be_streamed(tmp_path):
    refused(tmp_path, sub(r" 43, 44,", ""), "stream_packets", r"needs packets \[43, 44\]")


def test_bad_protocol_and_opcode_and_version(tmp_path):
    refused(tmp_path, sub(r'^protocol = "v3"', 'protocol = "v9"'), "protocol", "expected one of")
    refused(tmp_path, sub(r"^opcodes = \[7,", "opcodes = [147, 7,"), "opcodes[0]", "not a v3 opcode")
    edit = sub(r'^firmware_version = "3.4.1"', 'firmware_version = "new"')
    refused(tmp_path, edit, "firmware_version", "like")


def test_broken_toml_and_unknown_name(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(ConfigError, match=r"broken.toml: toml: "):
        load_profile(path)
    with pytest.raises(ConfigError, match="no profile named 'create9'"):
        load_profile("create9")
    with pytest.raises(ConfigError, match="file: not found"):
        load_profile(tmp_path / "absent.toml")
