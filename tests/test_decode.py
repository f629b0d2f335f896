"""`tc-robot decode` as a user runs it, on a capture of frames plus garbage."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.stream import encode_stream_frame
from tc_robot.core.profiles import load_profile


def run_decode(*args, stdin=None):
    return subprocess.run(
        [sys.executable, "-m", "tc_robot", "decode", *args],
        input=stdin,
        capture_output=True,
        timeout=60,
    )


def capture(seed: int = 0):
    rng = np.random.default_rng(seed)
    ids = load_profile("create2").stream_packets
    data = bytearray(rng.integers(0, 256, 17, dtype=np.uint8).tobytes())  # starts mid-frame
    truth = []
    for k in range(20):
        values = {i: int(rng.integers(P.PACKETS[i].lo, P.PACKETS[i].hi + 1)) for i in P.expand(ids)}
        frame = bytearray(encode_stream_frame(ids, values))
        if k == 5:
            frame[30] ^= 0x40  # a corrupted frame: must be dropped
        else:
            truth.append((len(data), {str(i): v for i, v in values.items()}))
        data += frame
        if k % 4 == 3:
            data += b"\x13\x49" + rng.integers(0, 256, 9, dtype=np.uint8).tobytes()  # line noise
    return bytes(data), truth, ids


def test_decode_capture_file(tmp_path):
    data, truth, ids = capture()
    path = tmp_path / "capture.bin"
    path.write_bytes(data)
    for extra in ([], ["--ids", ",".join(map(str, ids))]):
        res = run_decode(*extra, str(path))
        assert res.returncode == 0, res.stderr
        lines = [json.loads(line) for line in res.stdout.decode().splitlines()]
        frames, stats = lines[:-1], lines[-1]
        assert [(f["offset"], f["packets"]) for f in frames] == truth
        assert stats["frames"] == len(truth) == 19
        assert stats["bad_checksums"] + stats["resyncs"] >= 1
        assert set(stats) == {"frames", "bad_checksums", "resyncs", "skipped_bytes"}
        assert stats["skipped_bytes"] == len(data) - 19 * len(encode_stream_frame(ids, truth_values(ids)))


def truth_values(ids):
    return {i: 0 for i in P.expand(ids)}


def test_decode_stdin_groups_expanded_and_profile_packet_set():
    f = encode_stream_frame([100], {i: 1 for i in range(7, 59)})
    res = run_decode("-", stdin=b"junk" + f)
    lines = res.stdout.decode().splitlines()
    assert json.loads(lines[0]) == {"offset": 4, "packets": {str(i): 1 for i in range(7, 59)}}
    # a Create 1 has no packet 100: the same bytes are not a frame for it
    res = run_decode("--profile", "create1", "-", stdin=b"junk" + f)
    lines = res.stdout.decode().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["frames"] == 0


def test_decode_missing_file_and_bad_ids(tmp_path):
    res = run_decode(str(tmp_path / "nope.bin"))
    assert res.returncode == 2 and b"nope.bin" in res.stderr and res.stdout == b""
    res = run_decode("--ids", "7,x", str(tmp_path / "nope.bin"))
    assert res.returncode == 2 and b"--ids" in res.stderr
