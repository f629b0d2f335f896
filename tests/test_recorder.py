"""Flight recorder, log reader/recovery and Foxglove message builders: real MCAP files, real signals."""

from __future__ import annotations

import errno
import io
import json
import logging
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from tc_robot.core import foxglove as fg
from tc_robot.shell.logread import MAGIC, LogFollower, is_finished, read_log, read_metadata, recover, scan
from tc_robot.shell.recorder import TOPIC_SCHEMAS, FlightRecorder, _jsonable, _Writer, encode_json, schema_for

# --------------------------------------------------------------------------------------------
# Foxglove builders


def test_grid_is_row_major_with_columns_fastest():
    states = np.zeros((4, 3), dtype=np.uint8)  # 4 cols, 3 rows, indexed [col, row]
    states[3, 0] = 2  # bottom-right
    states[0, 2] = 3  # top-left
    msg = fg.grid(1.5, states, origin=(-0.6, -0.3), cell_size=0.3)
    assert msg["column_count"] == 4 and msg["row_stride"] == 4 and msg["cell_stride"] == 1
    assert msg["fields"] == [{"name": "state", "offset": 0, "type": 1}]
    raw = np.frombuffer(__import__("base64").b64decode(msg["data"]), dtype=np.uint8)
    assert len(raw) == 12
    assert raw[0 * 4 + 3] == 2 and raw[2 * 4 + 0] == 3 and raw.sum() == 5
    assert msg["pose"]["position"] == {"x": -0.6, "y": -0.3, "z": 0.0}
    assert np.array_equal(fg.grid_states(msg), states)


def test_every_builder_validates_against_its_schema_and_validator_catches_errors():
    msgs = {
        "foxglove.PoseInFrame": fg.pose_in_frame(2.0, 1.0, 2.0, np.pi / 2),
        "foxglove.FrameTransform": fg.frame_transform(2.0, "world", "robot", 1.0, 2.0, 0.5),
        "foxglove.Grid": fg.grid(2.0, np.ones((5, 4), np.uint8), (0.0, 0.0), 0.3),
        "foxglove.Log": fg.log(2.0, "warning", "bump", "tc_robot.motion"),
        "foxglove.SceneUpdate": fg.coverage_scene(
            2.0,
            cable=[(0, 0), (1, 0), (1, 1)],
            saddle_lines=[[(0.15, 0.15), (0.45, 0.15)]],
            split_cells=[(0.45, 0.45)],
            base=(0.15, 0.15),
            cell_size=0.3,
        ),
    }
    for name, msg in msgs.items():
        assert fg.validate(json.loads(json.dumps(msg)), fg.SCHEMAS[name]) == [], name
    q = msgs["foxglove.PoseInFrame"]["pose"]["orientation"]
    assert q["z"] == pytest.approx(np.sqrt(0.5)) and q["w"] == pytest.approx(np.sqrt(0.5))
    scene = msgs["foxglove.SceneUpdate"]
    assert [e["id"] for e in scene["entities"]] == ["cable", "saddle_lines", "split_cells", "base"]
    assert scene["entities"][0]["lines"][0]["type"] == fg.LINE_STRIP
    assert len(scene["entities"][0]["lines"][0]["points"]) == 3
    # The validator is not a rubber stamp.
    bad = fg.pose_in_frame(1.0, 0, 0, 0)
    del bad["frame_id"]
    bad["pose"]["position"]["x"] = "1"
    errs = fg.validate(bad, fg.SCHEMAS["foxglove.PoseInFrame"])
    assert any("frame_id" in e for e in errs) and any("position.x" in e for e in errs)
    assert fg.validate(fg.log(0, 9, "x"), fg.SCHEMAS["foxglove.Log"])  # level 9 is not an enum value
    assert fg.timestamp(-1.0) == {"sec": 0, "nsec": 0} and fg.timestamp(1.25) == {"sec": 1, "nsec": 250000000}


# --------------------------------------------------------------------------------------------
# Recorder round trip


def test_round_trip_schemas_metadata_and_order(tmp_path: Path):
    rec = FlightRecorder(tmp_path, clock_ns=lambda: 5_000_000_000)
    rec.metadata("config", {"cell_size": "0.3", "n": 3})  # values are stringified
    rec.write("/ekf/pose", 1.0, fg.pose_in_frame(1.0, 0.5, 0.25, 0.1))
    rec.write_bytes("/oi/rx", 1.01, b"\x13\x03\x07\x00\xe3")
    rec.write("/status", 1.02, {"coverage": 0.5, "cells_covered": 3, "nan": float("nan")})
    rec.write("/debug/my_thing", 0.5, {"t": 0.5, "v": np.float64(2.5), "arr": np.arange(3)})
    rec.write("/grid", 1.03, fg.grid(1.03, np.full((3, 2), 3, np.uint8), (0, 0), 0.3))
    assert rec.path.name.startswith("tc-robot-") and rec.path.name.endswith("-0.mcap")
    rec.close()
    rec.close()  # idempotent
    rec.write("/status", 2.0, {"coverage": 1.0})
    assert rec.stats.messages == 5 and rec.stats.dropped == 1 and rec.stats.files == 1
    assert rec.stats.bytes == rec.path.stat().st_size and is_finished(rec.path)

    msgs = list(read_log(rec.path))
    assert [m.topic for m in msgs] == ["/debug/my_thing", "/ekf/pose", "/oi/rx", "/status", "/grid"]
    assert msgs[0].log_time_ns == 500_000_000 and msgs[0].payload["arr"] == [0, 1, 2]
    assert msgs[2].payload == {"t": 1.01, "data": "EwMHAOM="}
    assert msgs[3].payload["t"] == 1.02 and msgs[3].payload["nan"] is None  # NaN is not JSON
    assert [m.topic for m in read_log(rec.path, topics=["/oi/rx"])] == ["/oi/rx"]

    meta = read_metadata(rec.path)
    assert meta["config"] == {"cell_size": "0.3", "n": "3"}
    clock = meta["clock"]
    assert abs(int(clock["wall_minus_daemon_ns"]) + 5e9 - time.time_ns()) < 60e9

    with open(rec.path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    assert by_topic["/ekf/pose"].name == "foxglove.PoseInFrame"
    assert by_topic["/grid"].name == "foxglove.Grid"
    assert by_topic["/oi/rx"].name == "tc_robot.Bytes"
    assert by_topic["/debug/my_thing"].name == "tc_robot.DebugMyThing"
    assert all(s.encoding == "jsonschema" for s in by_topic.values())
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    # What was stored validates against the schema stored next to it.
    for m in msgs:
        schema = json.loads(by_topic[m.topic].data)
        assert fg.validate(m.payload, schema) == [], m.topic


def test_fast_writer_writes_the_same_file_as_mcap_writer():
    def build(cls) -> bytes:
        f = io.BytesIO()
        w = cls(f, chunk_size=2048, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema("s", SchemaEncoding.JSONSchema, b"{}")
        chs = [w.register_channel(f"/c{i}", MessageEncoding.JSON, sid) for i in range(3)]
        rnd = random.Random(3)
        for i in range(3000):
            t = rnd.randint(0, 10**12)  # out of order too: the start/end times must match
            w.add_message(chs[i % len(chs)], t, rnd.randbytes(rnd.randint(0, 300)), t)
            if i % 701 == 0:
                w.flush()
            if i == 1500:  # a channel (and a schema) registered mid-chunk, after queued messages
                sid2 = w.register_schema("s2", SchemaEncoding.JSONSchema, b"{}")
                chs.append(w.register_channel("/late", MessageEncoding.JSON, sid2))
            if i == 2100:
                w.add_metadata("m", {"k": "v"})
        w.finish()
        return f.getvalue()

    assert build(_Writer) == build(Writer)


def test_encode_json_is_compact_json_of_the_payload():
    payloads = [
        {
            "t": 0.1 + 0.2,
            "a": [1, 2.5, None, True],
            "s": '\u00e9"\n',
            "b": {"x": np.float64(0.1), "y": np.arange(3)},
            "tiny": 1e-05,
        },
        {"t": 1.0, "tuple": (1, 2), "bytes": b"\x00\x01", "set": {3, 1, 2}, "n": np.int64(5), 7: "int key"},
    ]
    for p in payloads:
        data = encode_json(p)
        assert b", " not in data and b": " not in data  # compact separators
        assert json.loads(data) == json.loads(json.dumps(p, default=_jsonable))  # the same values
    # NaN and inf become null, at any depth; a cycle fails (write() drops such a message)
    assert encode_json({"t": float("nan"), "v": [float("inf"), {"w": np.array([1.0, np.nan])}]}) == (
        b'{"t":null,"v":[null,{"w":[1.0,null]}]}'
    )
    cyclic: dict = {"t": 1.0}
    cyclic["self"] = cyclic
    with pytest.raises(TypeError):
        encode_json(cyclic)
    assert encode_json({"t": 2.0}) == b'{"t":2.0}'  # and the encoder still works after a failure


def test_topic_table_is_complete():
    for topic in ["/oi/rx", "/tether/rx", "/oi/tx", "/clock/timer", "/oi/sensors", "/tether/reading"]:
        assert topic in TOPIC_SCHEMAS
    assert "/odom" in TOPIC_SCHEMAS
    for topic in ["/ekf/pose", "/ekf/state", "/grid", "/scene", "/cable", "/planner/event", "/cmd/motion"]:
        assert topic in TOPIC_SCHEMAS
    for topic in ["/status", "/log", "/truth/pose", "/truth/cable", "/referee"]:
        assert topic in TOPIC_SCHEMAS
    assert schema_for("/truth/pose")[0] == "foxglove.PoseInFrame"
    assert schema_for("/scene")[0] == "foxglove.SceneUpdate"
    name, schema = schema_for("/x-y/z")
    assert name == "tc_robot.XYZ" and schema["type"] == "object"


def test_rotation_repeats_metadata_and_keeps_every_message(tmp_path: Path):
    rec = FlightRecorder(tmp_path, prefix="rot", rotate_bytes=40_000, chunk_size=4096, compression="none")
    rec.metadata("profile", {"name": "create2"})
    for i in range(3000):
        rec.write("/cable", i * 0.01, {"points": [[0, 0], [i, 1]], "length_m": float(i)})
    rec.close()
    files = sorted(tmp_path.glob("rot-*.mcap"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    assert len(files) == rec.stats.files >= 3
    assert [int(p.stem.rsplit("-", 1)[1]) for p in files] == list(range(len(files)))
    assert len({p.stem.rsplit("-", 1)[0] for p in files}) == 1  # same prefix and session stamp
    total = 0
    for p in files:
        assert is_finished(p)
        assert read_metadata(p)["profile"] == {"name": "create2"} and "clock" in read_metadata(p)
        total += sum(1 for _ in read_log(p))
    assert total == 3000 and rec.stats.dropped == 0


def test_full_disk_never_raises_and_counts_drops(tmp_path: Path, caplog):
    rec = FlightRecorder(tmp_path, flush_interval_s=0.0)
    rec.write("/status", 1.0, {"coverage": 0.1})

    def enospc(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    rec._file.write = enospc  # the next flush hits a full disk
    with caplog.at_level(logging.ERROR, logger="tc_robot.recorder"):
        for i in range(20):
            rec.write("/status", 1.0 + i, {"coverage": 0.2})
        rec.write("/status", 3.0, {"bad": object()})  # unserialisable payload
    assert rec.stats.dropped >= 20
    assert any("No space left" in r.getMessage() for r in caplog.records)
    rec.flush()
    rec.close()  # no exception either


def test_truncated_file_reads_a_prefix_at_any_cut(tmp_path: Path):
    rec = FlightRecorder(tmp_path, chunk_size=2048, flush_interval_s=1e9, fsync_interval_s=None)
    for i in range(2000):
        rec.write("/cable", i * 0.01, {"points": [[0, 0], [1, i]], "length_m": float(i)})
        if i % 100 == 99:
            rec.flush()
    rec.close()
    data = rec.path.read_bytes()
    cut_file = tmp_path / "cut.mcap"
    last = 0
    for frac in [0.0, 0.001, 0.1, 0.33, 0.5, 0.77, 0.999]:
        cut_file.write_bytes(data[: int(len(data) * frac)])
        assert not is_finished(cut_file)
        got = [m.payload["length_m"] for m in read_log(cut_file)]
        assert got == [float(i) for i in range(len(got))]  # a prefix, in order, no exception
        assert len(got) >= last
        last = len(got)
    assert last >= 1900  # near the end, at most the last flushed group is gone


def test_a_live_log_followed_a_piece_at_a_time_yields_every_message_once(tmp_path: Path):
    # The recorder writes while a follower polls; the file grows in pieces of any size, cut
    # inside records and chunks. Every message comes out once, in order, and the finished file
    # (summary, footer) adds none.
    rec = FlightRecorder(tmp_path, chunk_size=2048, flush_interval_s=1e9, fsync_interval_s=None)
    for i in range(1500):
        rec.write("/cable", i * 0.01, {"points": [[0, 0], [1, i]], "length_m": float(i)})
        rec.write("/status", i * 0.01, {"coverage": i / 1500})
        if i % 50 == 49:
            rec.flush()
    rec.close()
    data = rec.path.read_bytes()
    live = tmp_path / "live.mcap"
    follower = LogFollower(live)
    assert follower.poll() == []  # not created yet
    rng = random.Random(5)
    got, at = [], 0
    with open(live, "wb") as f:
        while at < len(data):
            n = rng.randint(1, 5000)
            f.write(data[at : at + n])
            f.flush()
            at += n
            got += [m.payload["length_m"] for m in follower.poll(["/cable"])]
    assert got == [float(i) for i in range(1500)]
    assert follower.poll() == []


def test_a_followed_log_with_a_corrupt_length_names_the_byte(tmp_path: Path):
    rec = FlightRecorder(tmp_path, chunk_size=2048, flush_interval_s=1e9, fsync_interval_s=None)
    rec.write("/status", 0.0, {"coverage": 0.0})
    rec.close()
    data = bytearray(rec.path.read_bytes())
    at = len(MAGIC)  # the header record: opcode, then its u64 length
    data[at + 1 : at + 9] = (2**40).to_bytes(8, "little")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    follower = LogFollower(bad)
    assert follower.poll() == []  # what precedes it: nothing
    with pytest.raises(ValueError, match=f"record at byte {at} claims"):
        follower.poll()


def test_a_followed_log_skips_a_damaged_chunk_counts_it_and_reads_on(tmp_path: Path):
    rec = FlightRecorder(tmp_path, chunk_size=2048, flush_interval_s=1e9, fsync_interval_s=None)
    for i in range(300):
        rec.write("/cable", i * 0.01, {"points": [[0, 0], [1, i]], "length_m": float(i)})
    rec.close()
    good = [m.payload["length_m"] for m in LogFollower(rec.path).poll(["/cable"])]
    assert good == [float(i) for i in range(300)]
    data = bytearray(rec.path.read_bytes())
    chunks = [c for c in _top_level_records(bytes(data)) if c[1] == 0x06]
    at, _, n = chunks[len(chunks) // 2]  # a chunk in the middle: garble its compressed records
    for k in range(at + n - 40, at + n):
        data[k] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    follower = LogFollower(bad)
    got = [m.payload["length_m"] for m in follower.poll(["/cable"])]
    assert len(follower.damaged) == 1 and f"record at byte {at}:" in follower.damaged[0]
    assert 0 < len(got) < 300 and got == sorted(got) and set(got) < set(good)
    assert got[-1] == 299.0  # the chunks after the damaged one are read


def _top_level_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, total length) of each top-level record after the magic."""
    out, q = [], len(MAGIC)
    while q + 9 <= len(data):
        n = int.from_bytes(data[q + 1 : q + 9], "little")
        out.append((q, data[q], 9 + n))
        q += 9 + n
    return out


# --------------------------------------------------------------------------------------------
# Real processes, real signals

CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    from tc_robot.shell.recorder import FlightRecorder
    rec = FlightRecorder(sys.argv[1], prefix="crash")
    if sys.argv[2] == "term":
        def on_term(signum, frame):
            # close() inside write() is deferred; SystemExit unwinds through write(), which then
            # finishes the file (os._exit here would skip that).
            rec.close()
            sys.exit(0)
        signal.signal(signal.SIGTERM, on_term)
    rec.metadata("config", {"run": "child"})
    out = sys.stdout.fileno()
    i = 0
    while True:
        now = time.time()
        rec.write("/status", i * 0.002, {"i": i, "wall": now, "coverage": 0.0})
        if sys.argv[2] == "kill" or i == 0:
            os.write(out, b"%d %.6f\\n" % (i, now))   # unbuffered: the parent sees what was sent
            time.sleep(0.002)
        i += 1
    """
)


def _run_child(tmp_path: Path, mode: str, run_s: float, sig: int) -> list[tuple[int, float]]:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path), mode], stdout=subprocess.PIPE)
    first = proc.stdout.readline()  # recording has started (imports can be slow on a busy box)
    assert first, "child did not start recording"
    time.sleep(run_s)
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=20)
    lines = [first.decode(), *out.decode().splitlines()]
    sent = [(int(a), float(b)) for a, b in (ln.split() for ln in lines if ln.strip())]
    assert mode != "kill" or len(sent) > 100, "child did not record"
    return sent


def test_kill_9_loses_under_a_second_and_next_start_recovers(tmp_path: Path, caplog):
    sent = _run_child(tmp_path, "kill", 2.5, signal.SIGKILL)
    (path,) = list(tmp_path.glob("crash-*.mcap"))
    assert not is_finished(path)
    got = [m.payload for m in read_log(path)]
    assert [p["i"] for p in got] == list(range(len(got)))  # a gap-free prefix
    lost_s = sent[-1][1] - got[-1]["wall"]
    print(f"kill -9: {len(sent) - len(got)} of {len(sent)} messages lost = {lost_s:.3f} s of recording")
    assert lost_s <= 1.0
    assert read_metadata(path)["config"] == {"run": "child"}
    n_scanned = len(scan(path).messages)

    with caplog.at_level(logging.WARNING, logger="tc_robot.logread"):
        rec = FlightRecorder(tmp_path, prefix="crash")
    rec.close()
    assert rec.recovered == [path]
    assert any("recovered unfinished log" in r.getMessage() for r in caplog.records)
    assert is_finished(path) and (tmp_path / (path.name + ".partial")).exists()
    assert sum(1 for _ in read_log(path)) == n_scanned
    info = read_metadata(path)["recovered"]
    assert info["messages"] == str(n_scanned) and info["original"] == path.name + ".partial"
    with open(path, "rb") as f:  # indexed reading works again (summary + footer)
        assert make_reader(f).get_summary().statistics.message_count == n_scanned
    assert recover(path) == path  # a finished file is left alone


def test_sigterm_handler_close_finishes_the_file(tmp_path: Path):
    # The child writes flat out, so the signal usually lands inside write(): the deferred path.
    _run_child(tmp_path, "term", 1.0, signal.SIGTERM)
    (path,) = list(tmp_path.glob("crash-*.mcap"))
    assert is_finished(path)
    got = [m.payload["i"] for m in read_log(path)]
    assert got == list(range(len(got))) and len(got) > 1000


def test_live_file_of_another_recorder_is_not_recovered(tmp_path: Path):
    a = FlightRecorder(tmp_path, prefix="live")
    a.write("/status", 1.0, {"coverage": 0.0})
    a.flush()
    b = FlightRecorder(tmp_path, prefix="live")  # same dir, same prefix, same second
    assert b.recovered == [] and b.path != a.path
    a.write("/status", 2.0, {"coverage": 0.1})
    a.close()
    b.close()
    assert not list(tmp_path.glob("*.partial"))
    assert [m.payload["coverage"] for m in read_log(a.path)] == [0.0, 0.1]


def test_background_recovery_skips_own_file(tmp_path: Path):
    first = FlightRecorder(tmp_path, prefix="bg", chunk_size=1024)
    for i in range(500):
        first.write("/status", i * 0.01, {"coverage": i / 500})
    first.close()
    data = first.path.read_bytes()
    first.path.write_bytes(data[: len(data) * 2 // 3])  # as if the run had died mid-file
    rec = FlightRecorder(tmp_path, prefix="bg", recover_unfinished="background")
    rec.write("/status", 9.0, {"coverage": 1.0})
    rec.recovery_thread.join(timeout=20)
    assert rec.recovered == [first.path] and is_finished(first.path)
    assert not is_finished(rec.path)  # the live file was not touched
    rec.close()
    assert is_finished(rec.path) and [m.payload["coverage"] for m in read_log(rec.path)] == [1.0]


def test_recovery_fast_path_matches_full_decode_at_every_kind_of_cut(tmp_path: Path):
    from tc_robot.shell.logread import _rewrite

    rec = FlightRecorder(tmp_path, prefix="cut", chunk_size=4096, flush_interval_s=1e9)
    rec.metadata("profile", {"name": "create2"})
    for i in range(3000):
        rec.write("/cable", i * 0.01, {"points": [[0, 0], [1, i]], "length_m": float(i)})
        rec.write_bytes("/oi/rx", i * 0.01 + 0.001, bytes([i % 256]) * 7)
        if i % 150 == 149:
            rec.flush()
    rec.flush()
    whole = rec.path.read_bytes()  # unfinished: no summary yet
    rec.close()
    damaged = bytearray(whole)
    damaged[len(whole) // 2 : len(whole) // 2 + 40] = b"\xff" * 40  # garbage inside a chunk
    cases = {f"cut{k}": whole[: len(whole) * k // 7 + k] for k in range(1, 7)}
    cases["damaged"], cases["complete"] = bytes(damaged), whole
    for name, blob in cases.items():
        src = tmp_path / f"{name}.mcap"
        src.write_bytes(blob)
        slow = tmp_path / f"{name}-slow.mcap"
        _rewrite(src, slow, {"source": name}, "zstd")
        expected = [(m.topic, m.log_time_ns, m.payload) for m in read_log(slow)]
        recover(src)
        got = [(m.topic, m.log_time_ns, m.payload) for m in read_log(src)]
        assert got == expected, name
        with open(src, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            stats = reader.get_summary().statistics
            assert stats.message_count == len(got)
            assert sum(1 for _ in reader.iter_messages(topics=["/oi/rx"])) == sum(
                t == "/oi/rx" for t, *_ in got
            )
        assert read_metadata(src)["profile"] == {"name": "create2"}
        assert read_metadata(src)["recovered"]["messages"] == str(len(got))
    assert len(expected) == 6000  # "complete": nothing lost when every chunk was flushed


def test_log_handler_forwards_records_but_not_its_own(tmp_path: Path):
    from tc_robot.shell.recorder import RecorderLogHandler

    rec = FlightRecorder(tmp_path)
    handler = RecorderLogHandler(rec, clock=lambda: 7.5)
    logger = logging.getLogger("tc_robot.test_motion")
    logger.addHandler(handler)
    logging.getLogger("tc_robot.recorder").addHandler(handler)
    try:
        logger.warning("bump at %s", (3, 4))
        logging.getLogger("tc_robot.recorder").error("disk full")
    finally:
        logger.removeHandler(handler)
        logging.getLogger("tc_robot.recorder").removeHandler(handler)
    rec.close()
    (m,) = list(read_log(rec.path, topics=["/log"]))
    assert m.payload["message"] == "bump at (3, 4)" and m.payload["level"] == 3
    assert m.payload["name"] == "tc_robot.test_motion" and m.log_time_ns == 7_500_000_000
    assert fg.validate(m.payload, fg.SCHEMAS["foxglove.Log"]) == []


def test_finished_file_is_read_in_log_time_order_across_chunks(tmp_path: Path):
    rng = np.random.default_rng(3)
    rec = FlightRecorder(tmp_path, chunk_size=1024, flush_interval_s=1e9)
    written = []
    for i in range(4000):
        t = round(1.0 + i * 0.01 + float(rng.uniform(-0.3, 0.3)), 6)  # rx stamps earlier than the write
        topic = "/oi/rx" if i % 3 else "/status"
        rec.write(topic, t, {"i": i})
        written.append((int(t * 1e9), i, topic))
    rec.close()
    assert is_finished(rec.path)
    with open(rec.path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 20
    expect = [(lt, i) for lt, i, _ in sorted(written)]
    assert [(m.log_time_ns, m.payload["i"]) for m in read_log(rec.path)] == expect
    expect_status = [(lt, i) for lt, i, topic in sorted(written) if topic == "/status"]
    assert [(m.log_time_ns, m.payload["i"]) for m in read_log(rec.path, topics=["/status"])] == expect_status


ROTATING_CHILD = textwrap.dedent(
    """
    import sys, time
    from tc_robot.shell.recorder import FlightRecorder
    rec = FlightRecorder(sys.argv[1], chunk_size=4096, rotate_bytes=40_000, fsync_interval_s=None)
    for i in range(3000):
        rec.write("/status", i * 0.01, {"state": "moving", "coverage": 0.5, "cells_covered": i,
                                        "cells_known": 3000, "payout_m": 1.0, "sigma_xy_m": 0.01})
        if i % 100 == 99:
            rec.flush()
            time.sleep(0.05)
    rec.close()
    """
)


def test_watch_follows_a_log_directory_across_rotations(tmp_path: Path):
    # A real writer process rotating its log every 40 kB while `tc-robot watch DIR --every 0`
    # follows: every status line comes out once, in order, across the files, and watch ends by
    # itself when the last file is finished.
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    cli = [sys.executable, "-m", "tc_robot", "watch", str(log_dir), "--every", "0", "--timeout", "60"]
    watch = subprocess.Popen(cli, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    writer = subprocess.run([sys.executable, "-c", ROTATING_CHILD, str(log_dir)], timeout=60)
    assert writer.returncode == 0
    out, err = watch.communicate(timeout=60)
    assert watch.returncode == 0, err
    files = sorted(log_dir.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))  # <stamp>-<n>
    assert len(files) >= 3
    lines = out.splitlines()
    followed = [ln.removeprefix("following ") for ln in lines if ln.startswith("following ")]
    assert followed == [str(f) for f in files]
    covered = [int(ln.split("covered ")[1].split()[0]) for ln in lines if "  status  " in ln]
    assert covered == list(range(3000))
    assert lines[-1] == f"{files[-1]}: finished"


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads any directory")
def test_watch_names_a_log_directory_it_may_not_read(tmp_path: Path):
    # The unit's log directory is 0750 tc-robot:tc-robot. A user outside the group used to be
    # told "no flight log yet" (glob reads an unreadable directory as empty).
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    (log_dir / "run.mcap").write_bytes(MAGIC)
    log_dir.chmod(0o300)
    try:
        cli = [sys.executable, "-m", "tc_robot", "watch", str(log_dir), "--once"]
        done = subprocess.run(cli, capture_output=True, text=True, timeout=60)
    finally:
        log_dir.chmod(0o700)
    assert done.returncode == 1
    assert f"{log_dir}: permission denied" in done.stderr and "usermod -aG tc-robot" in done.stderr
