"""`tc-robot bench parser`: StreamParser throughput on full Create 2 stream frames.

Feeds seeded random frames in the chunk sizes a serial read returns and reports frames/s and the
ratio to the 66.7 frames/s (one per 15 ms) a robot sends. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.stream import StreamParser, encode_stream_frame, frame_length
from tc_robot.core.profiles import load_profile

ROBOT_FRAMES_PER_S = 1 / 0.015  # 66.7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", default="create2", help="profile whose stream set is measured")
    parser.add_argument("--frames", type=int, default=20000, help="frames per run (default 20000)")
    parser.add_argument("--seed", type=int, default=0)


def _random_values(rng: np.random.Generator, ids: tuple[int, ...]) -> dict[int, int]:
    out = {}
    for i in P.expand(ids):
        spec = P.PACKETS[i]
        out[i] = int(rng.integers(spec.lo, spec.hi + 1))
    return out


def _capture(ids: tuple[int, ...], frames: int, rng: np.random.Generator) -> bytes:
    distinct = [encode_stream_frame(ids, _random_values(rng, ids)) for _ in range(256)]
    picks = rng.integers(0, len(distinct), frames)
    return b"".join(distinct[k] for k in picks)


def _measure(ids: tuple[int, ...], data: bytes, chunks: list[int], expected: bool) -> tuple[float, int]:
    parser = StreamParser(expected_ids=ids) if expected else StreamParser()
    feed = parser.feed
    pos = 0
    got = 0
    t0 = time.perf_counter()
    for size in chunks:
        got += len(feed(data[pos : pos + size], 0.0))
        pos += size
    got += len(feed(data[pos:], 0.0))
    return time.perf_counter() - t0, got


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    profile = load_profile(args.profile)
    ids = profile.stream_packets
    if frame_length(ids) < frame_length((100,)):
        ids = (100,)  # the largest frame a Create 2 can be asked for in one id
    length = frame_length(ids)
    data = _capture(ids, args.frames, rng)
    # A USB-serial adapter hands over what arrived since the last read: 1..~2 frames' worth.
    chunks = [int(c) for c in rng.integers(1, 2 * length, len(data) // length + 1)]
    total = 0
    chunk_list: list[int] = []
    for c in chunks:
        if total + c > len(data):
            break
        chunk_list.append(c)
        total += c

    rows = []
    for label, expected in (("expected ids", True), ("known ids", False)):
        best = None
        for _ in range(3):
            dt, got = _measure(ids, data, chunk_list, expected)
            if got != args.frames:
                raise SystemExit(f"bench parser: decoded {got} of {args.frames} frames ({label})")
            best = dt if best is None else min(best, dt)
        fps = args.frames / best
        rows.append((label, fps, fps / ROBOT_FRAMES_PER_S))

    print(f"stream frame: ids {list(ids)}, {length} bytes; {args.frames} frames, chunks 1..{2 * length} B")
    print(f"{'mode':<14}{'frames/s':>14}{'x real time':>14}")
    for label, fps, x in rows:
        print(f"{label:<14}{fps:>14.0f}{x:>14.1f}")
    fps = rows[0][1]  # the daemon parses with the expected id list
    print(json.dumps({"frames_per_s": round(fps, 1), "x_realtime": round(fps / ROBOT_FRAMES_PER_S, 1)}))
    return 0
