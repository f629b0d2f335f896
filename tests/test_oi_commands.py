"""Command encoders: exact bytes, range checks, command lengths."""

from __future__ import annotations

import pytest

from tc_robot.core.oi import commands as C


def test_spec_drive_example():
    # spec p13: drive -200 mm/s on radius 500 mm -> [137][255][56][1][244]
    assert C.drive(-200, 500) == bytes([137, 255, 56, 1, 244])


def test_drive_special_radii():
    assert C.drive(100, C.STRAIGHT) == bytes([137, 0, 100, 0x80, 0x00])
    assert C.drive(100, 32767) == bytes([137, 0, 100, 0x7F, 0xFF])
    assert C.drive(50, C.SPIN_CW) == bytes([137, 0, 50, 0xFF, 0xFF])
    assert C.drive(50, C.SPIN_CCW) == bytes([137, 0, 50, 0, 1])


def test_drive_direct_sends_right_wheel_first():
    assert C.drive_direct(right_mm_s=100, left_mm_s=-100) == bytes([145, 0, 100, 0xFF, 0x9C])


def test_drive_pwm_and_simple_commands():
    assert C.drive_pwm(255, -255) == bytes([146, 0, 255, 0xFF, 0x01])
    assert C.start() + C.safe() + C.full() + C.stop() + C.reset() == bytes([128, 131, 132, 173, 7])
    assert C.control() + C.power() + C.seek_dock() == bytes([130, 133, 143])
    assert C.spot() + C.clean() + C.max_clean() == bytes([134, 135, 136])
    assert C.pause_resume(False) == bytes([150, 0]) and C.pause_resume(True) == bytes([150, 1])


@pytest.mark.parametrize(
    "call,arg",
    [
        (lambda: C.drive(501, 0), "velocity_mm_s"),
        (lambda: C.drive(0, 2001), "radius_mm"),
        (lambda: C.drive_direct(0, -501), "left_mm_s"),
        (lambda: C.drive_direct(600, 0), "right_mm_s"),
        (lambda: C.drive_pwm(256, 0), "right"),
        (lambda: C.motors(32), "bits"),
        (lambda: C.pwm_motors(0, 0, -1), "vacuum"),
        (lambda: C.leds(0, 256, 0), "color"),
        (lambda: C.song(5, [(60, 16)]), "number"),
        (lambda: C.song(0, []), "notes"),
        (lambda: C.song(0, [(60, 16)] * 17), "notes"),
        (lambda: C.song(0, [(128, 16)]), "note"),
        (lambda: C.play(5), "number"),
        (lambda: C.sensors(59), "packet_id"),
        (lambda: C.stream([7, 99]), r"ids\[1\]"),
        (lambda: C.query_list([]), "ids"),
        (lambda: C.baud(12345), "rate_or_code"),
        (lambda: C.drive(1.5, 0), "velocity_mm_s"),
    ],
)
def test_out_of_range_arguments_raise_naming_the_argument(call, arg):
    with pytest.raises(ValueError, match=arg):
        call()


def test_pwm_motors_twos_complement():
    assert C.pwm_motors(-127, 127, 127) == bytes([144, 0x81, 0x7F, 0x7F])


def test_baud_accepts_codes_and_rates():
    assert C.baud(11) == bytes([129, 11])
    assert C.baud(115200) == bytes([129, 11])
    assert C.baud(19200) == bytes([129, 7])
    assert C.BAUD_CODES[10] == 57600


def test_song_play_leds_sensors_lists():
    assert C.song(3, [(60, 32), (0, 16)]) == bytes([140, 3, 2, 60, 32, 0, 16])
    assert C.song(15, [(60, 32)], max_song=15)[1] == 15  # Create 1 has 16 songs
    assert C.play(3) == bytes([141, 3])
    assert C.leds(0x0A, 128, 255) == bytes([139, 10, 128, 255])
    assert C.sensors(100) == bytes([142, 100])
    assert C.query_list([7, 43, 44]) == bytes([149, 3, 7, 43, 44])
    assert C.stream([29, 13]) == bytes([148, 2, 29, 13])
    assert C.stream([]) == bytes([148, 0])


@pytest.mark.parametrize(
    "cmd",
    [
        C.start(),
        C.drive(-200, 500),
        C.drive_direct(1, 2),
        C.leds(1, 2, 3),
        C.song(1, [(60, 8)] * 5),
        C.play(1),
        C.sensors(6),
        C.query_list([7, 8, 9]),
        C.stream([100]),
        C.pause_resume(True),
        C.baud(7),
        C.pwm_motors(1, 2, 3),
        C.motors(7),
        C.drive_pwm(1, 1),
        C.stop(),
        C.reset(),
    ],
)
def test_command_length_of_every_encoder(cmd):
    assert C.command_length(cmd) == len(cmd)
    # one byte short of a variable command's count byte -> need more
    if C.OPCODES[cmd[0]].data_len is None:
        head = 3 if cmd[0] == 140 else 2
        assert C.command_length(cmd[: head - 1]) is None
        assert C.command_length(cmd[:head]) == len(cmd)


def test_command_length_unknown_and_protocol_differences():
    assert C.command_length(b"") is None
    assert C.command_length(bytes([147, 0])) == -1  # removed on Create 2
    assert C.command_length(bytes([147, 0]), protocol="v2") == 2  # Create 1 digital outputs
    assert C.command_length(bytes([136]), protocol="v3") == 1  # Max clean
    assert C.command_length(bytes([136, 1]), protocol="v2") == 2  # Create 1 Demo [n]
    assert C.command_length(bytes([152, 3, 1, 2, 3]), protocol="v2") == 5  # Script
    assert C.command_length(bytes([146, 0, 0, 0, 0]), protocol="v2") == -1  # no Drive PWM
    assert C.command_length(bytes([167]) + bytes(15)) == 16  # Schedule
