"""Encoder wrap arithmetic and firmware corrections."""

from __future__ import annotations

import dataclasses

import pytest

from tc_robot.core.oi.odometry import (
    FirmwareVersion,
    angle_deg,
    distance_valid,
    encoder_delta,
    ir_byte,
    oi_mode,
    parse_firmware_version,
)
from tc_robot.core.profiles import load_profile

CREATE2 = load_profile("create2")


def test_forward_wrap():
    assert encoder_delta(5, 65530) == 11


def test_backward_wrap():
    # libcreate turns this into +65526 (a 29 m jump); the true motion is 11 counts backwards
    assert encoder_delta(65530, 5) == -11


@pytest.mark.parametrize(
    "old,new,delta",
    [(0, 0, 0), (100, 250, 150), (250, 100, -150), (32767, -32768, 1), (-32768, 32767, -1), (-3, 4, 7)],
)
def test_signed_and_unsigned_raw_values(old, new, delta):
    assert encoder_delta(new, old) == delta
    assert encoder_delta(new & 0xFFFF, old & 0xFFFF) == delta  # Roomba 500 reports them unsigned


def test_firmware_banners():
    assert parse_firmware_version("r3_robot/tags/release-3.3.0:4975") == FirmwareVersion(3, 3, 0)
    banner = b"bl-start\r\nr3-robot/tags/release-stm32-3.7.1:6174 CLEAN\r\n"
    assert parse_firmware_version(banner) == (3, 7, 1)
    assert parse_firmware_version("2007-05-14-1715-L  bootloader") is None  # a date, not a version
    assert parse_firmware_version("3.4.1") == (3, 4, 1)
    assert FirmwareVersion(3, 4, 0) < FirmwareVersion(3, 4, 1) < FirmwareVersion(3, 10, 0)
    assert str(FirmwareVersion(3, 2, 6)) == "3.2.6"


def test_angle_bug_corrected_at_or_below_340_only():
    assert angle_deg(-30, "3.4.0", CREATE2) == pytest.approx(-30 / 0.324056)
    assert angle_deg(30, FirmwareVersion(3, 2, 6), CREATE2) == pytest.approx(92.5766, abs=1e-3)
    assert angle_deg(30, "3.4.1", CREATE2) == 30.0
    assert angle_deg(30, None, CREATE2) == 30.0  # assumed firmware 3.4.1
    old = dataclasses.replace(CREATE2, firmware_version="3.3.0")
    assert angle_deg(30, None, old) == pytest.approx(30 / 0.324056)
    assert angle_deg(30, "3.0.0", load_profile("create1")) == 30.0  # no such quirk on Create 1


def test_distance_valid_from_330():
    assert distance_valid("3.2.6", CREATE2) is False
    assert distance_valid("3.3.0", CREATE2) is True
    assert distance_valid(None, load_profile("create1")) is True


def test_mode_and_ir_quirks():
    assert oi_mode(3, CREATE2) == 3
    wifi = dataclasses.replace(CREATE2, quirks=dataclasses.replace(CREATE2.quirks, mode_off_by_one=True))
    assert oi_mode(3, wifi) == 2 and oi_mode(4, wifi) == 3
    assert ir_byte(255, load_profile("create1")) is None and ir_byte(0, CREATE2) is None
    assert ir_byte(255, CREATE2) == 255
