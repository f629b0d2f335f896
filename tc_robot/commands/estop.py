"""`tc-robot estop`: stop the wheels and leave the robot in Passive, whatever state the daemon left.

The Create has no command timeout: a daemon killed while driving leaves it driving at its last
speed. The systemd unit runs this as ExecStopPost, so every way the service ends, including
kill -9 and a crash, ends with these bytes on the wire. It opens the port itself, needs nothing
else of tc-robot, and sends the stop sequence several times in case the robot's command parser
was in the middle of a command (a cut-off Drive leaves it waiting for data bytes, which our
first bytes then complete).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", default="/dev/irobot", help="the Create's serial port (default /dev/irobot)")
    p.add_argument("--baud", type=int, default=None, help="baud rate (default: the profile's)")
    p.add_argument("--profile", default="create2", help="firmware profile (default create2)")
    p.add_argument("--repeat", type=int, default=3, help="times to send the stop sequence")


def stop_bytes() -> bytes:
    from tc_robot.core.controller import stop_commands

    # Five zero bytes first: they complete any command the robot was waiting on (the longest
    # fixed-length one we send, Drive Direct, has four data bytes), then the real stop.
    return b"\x00" * 5 + b"".join(stop_commands())


def run(args: argparse.Namespace) -> int:
    import termios

    import serial

    baud = args.baud
    if baud is None:
        from tc_robot.core.profiles import load_profile

        try:
            baud = load_profile(args.profile).baud
        except Exception as e:  # noqa: BLE001 - an estop must not fail on a bad profile
            print(f"tc-robot estop: profile {args.profile}: {e}; using 115200", file=sys.stderr)
            baud = 115200
    try:
        port = serial.Serial(args.port, baud, timeout=0.2, write_timeout=0.5)
    except (OSError, serial.SerialException) as e:
        print(f"tc-robot estop: cannot open {args.port}: {e}", file=sys.stderr)
        return 1
    try:
        data = stop_bytes()
        for _ in range(max(1, args.repeat)):
            port.write(data)
            port.flush()
            time.sleep(0.02)
    except (OSError, serial.SerialException, termios.error) as e:
        # termios.error: the device vanished between write and drain (flush).
        print(f"tc-robot estop: writing to {args.port}: {e}", file=sys.stderr)
        return 1
    finally:
        with contextlib.suppress(Exception):
            port.close()
    print(f"tc-robot estop: stop sent to {args.port}")
    return 0
