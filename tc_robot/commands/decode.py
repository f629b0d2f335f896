"""`tc-robot decode`: a raw capture of the robot's serial output -> JSON lines, one per valid frame.

Each frame line is {"offset": <byte offset of its header>, "packets": {"<id>": <raw int>, ...}}
(groups expanded), and the last line holds the parser's stats. With --ids the frames must carry
exactly that id sequence (what was sent with Stream); without it, every id is checked against the
profile's packet set.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import BinaryIO

from tc_robot.core.oi.packets import ALL_IDS
from tc_robot.core.oi.stream import StreamParser
from tc_robot.core.profiles import load_profile
from tc_robot.errors import ConfigError

CHUNK = 1 << 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", default="create2", help="firmware profile name or file (create2)")
    parser.add_argument("--ids", default=None, help="ids the stream was requested with, e.g. 7,43,44")
    parser.add_argument("file", nargs="?", default="-", help="capture file, or - for standard input")


def _parse_ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part.isdigit() or int(part) not in ALL_IDS:
            raise ValueError(f"--ids: {part!r} is not a sensor packet id")
        ids.append(int(part))
    return ids


def run(args: argparse.Namespace) -> int:
    try:
        profile = load_profile(args.profile)
    except ConfigError as e:
        print(f"tc-robot decode: {e}", file=sys.stderr)
        return 2
    try:
        if args.ids:
            ids = _parse_ids(args.ids)
            bad = [i for i in ids if i not in profile.packet_ids]
            if bad:
                raise ValueError(f"--ids: packets {bad} do not exist on profile {profile.name}")
            parser = StreamParser(expected_ids=ids)
        else:
            parser = StreamParser(known_ids=profile.packet_ids)
    except ValueError as e:
        print(f"tc-robot decode: {e}", file=sys.stderr)
        return 2

    if args.file == "-":
        return _decode(sys.stdin.buffer, parser)
    try:
        f = open(args.file, "rb")  # noqa: SIM115 - closed below
    except OSError as e:
        print(f"tc-robot decode: cannot read {args.file}: {e.strerror or e}", file=sys.stderr)
        return 2
    with f:
        return _decode(f, parser)


def _decode(stream: BinaryIO, parser: StreamParser) -> int:
    out = sys.stdout
    dumps = json.dumps

    def emit(frames: list) -> None:
        for fr in frames:
            out.write(dumps({"offset": fr.offset, "packets": {str(k): v for k, v in fr.values.items()}}))
            out.write("\n")

    try:
        while chunk := stream.read(CHUNK):
            emit(parser.feed(chunk))
        emit(parser.finish())
    except BrokenPipeError:  # `tc-robot decode cap.bin | head`
        return 0
    except OSError as e:
        print(f"tc-robot decode: read error: {e.strerror or e}", file=sys.stderr)
        return 2
    out.write(dumps(parser.stats.to_dict()) + "\n")
    out.flush()
    return 0
