"""`tc-robot replay LOG.mcap --check` as a process: identical on a fresh log, a readable diff on
a log whose recorded bytes were altered, exit 2 on a missing or broken file.

The logs are made by the full stack on the virtual clock (`run_fullstack`: the same Runtime and
Controller as the daemon, every byte through the codec), which records a 30 s run in about a
second; the HIL tests replay logs recorded by the real daemon over real ptys.
"""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import hil
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tc_robot.shell.logread import is_finished, read_log
from tc_robot.shell.recorder import FlightRecorder
from tc_robot.shell.simloop import run_fullstack
from tc_robot.world import load_world


@pytest.fixture(scope="module")
def fresh_log(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("replay")
    rec = FlightRecorder(d, recover_unfinished=False)
    res = run_fullstack(load_world(hil.TINY_ROOM), noise="none", recorder=rec, max_sim_s=30)
    rec.close()
    assert res.log_path is not None and is_finished(res.log_path)
    return res.log_path


def rewrite(src: Path, dst: Path, edit) -> int:
    """Copy an MCAP file record by record (schemas, channels, messages, metadata) into a new
    finished file, passing each message through edit(topic, index_on_topic, payload) -> payload
    (a dict to keep, None to drop). Returns how many messages edit changed or dropped."""
    changed = 0
    counts: dict[str, int] = {}
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out, compression=CompressionType.ZSTD)
        w.start(profile="", library="tc-robot test rewrite")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id], channel.metadata
                )
            i = counts.get(channel.topic, 0)
            counts[channel.topic] = i + 1
            payload = json.loads(msg.data)
            new = edit(channel.topic, i, payload)
            if new is None:
                changed += 1
                continue
            data = msg.data
            if new != payload:
                changed += 1
                data = json.dumps(new).encode()
            w.add_message(channel_ids[channel.id], msg.log_time, data, msg.publish_time, msg.sequence)
        for md in reader.iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        w.finish()
    return changed


def oi_rx_with_bump(log: Path) -> int:
    """Index (on /oi/rx) of a chunk received while driving that holds a whole stream frame."""
    motion = [(m.t, m.payload) for m in read_log(log, ["/cmd/motion"])]
    driving = [t for t, p in motion if p["right_mm_s"] > 100 and p["left_mm_s"] > 100]
    assert driving, "the robot never drove straight in the recorded run"
    t_drive = driving[len(driving) // 2]
    for i, m in enumerate(read_log(log, ["/oi/rx"])):
        if m.t >= t_drive and _frame_at(base64.b64decode(m.payload["data"])) is not None:
            return i
    raise AssertionError("no /oi/rx chunk with a whole frame while driving")


def _frame_at(data: bytes) -> int | None:
    """Offset of the first whole, valid stream frame in data whose first packet is 7 (bumps)."""
    for i in range(len(data)):
        if data[i] != 19 or i + 3 >= len(data):
            continue
        n = data[i + 1]
        end = i + 2 + n  # the checksum byte
        if end < len(data) and data[i + 2] == 7 and sum(data[i : end + 1]) % 256 == 0:
            return i
    return None


def press_bumper(data: bytes) -> bytes:
    """The same bytes with both bump bits set in the first frame, its checksum fixed (so the
    frame is valid and says: bumped)."""
    i = _frame_at(data)
    assert i is not None
    b = bytearray(data)
    old = b[i + 3]
    b[i + 3] = old | 0b11
    end = i + 2 + b[i + 1]
    b[end] = (b[end] - (b[i + 3] - old)) % 256
    assert sum(b[i : end + 1]) % 256 == 0
    return bytes(b)


def replay_check(log: Path) -> tuple[int, str, dict]:
    r = hil.run_cli("replay", log, "--check", "--json", timeout=120)
    lines = r.stdout.strip().splitlines()
    summary = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
    return r.returncode, r.stdout + r.stderr, summary


def test_replay_check_passes_on_a_fresh_log(fresh_log):
    rc, out, summary = replay_check(fresh_log)
    assert rc == 0, out
    assert "identical" in out
    assert summary["identical"] is True
    n_tx = sum(1 for _ in read_log(fresh_log, ["/oi/tx"]))
    n_ev = sum(1 for _ in read_log(fresh_log, ["/planner/event"]))
    assert n_tx > 100 and n_ev > 5  # a real run, not an empty log
    assert summary["commands_recorded"] == summary["commands_replayed"] == n_tx
    assert summary["events_recorded"] == summary["events_replayed"] == n_ev


def test_replay_check_passes_on_a_faithful_copy(fresh_log, tmp_path):
    # The rewrite itself must not change anything, or the next tests prove nothing.
    copy = tmp_path / "copy.mcap"
    assert rewrite(fresh_log, copy, lambda topic, i, p: p) == 0
    rc, out, _ = replay_check(copy)
    assert rc == 0, out


def test_replay_check_fails_when_an_rx_frame_says_bumped(fresh_log, tmp_path):
    target = oi_rx_with_bump(fresh_log)

    def edit(topic, i, p):
        if topic == "/oi/rx" and i == target:
            data = press_bumper(base64.b64decode(p["data"]))
            return {**p, "data": base64.b64encode(data).decode()}
        return p

    altered = tmp_path / "bumped.mcap"
    assert rewrite(fresh_log, altered, edit) == 1
    rc, out, summary = replay_check(altered)
    assert rc == 1, out
    assert "DIFFERENT" in out
    assert "first difference at message #" in out
    assert "/oi/tx" in out or "/planner/event" in out
    assert "- recorded" in out and "+ replayed" in out
    assert summary["identical"] is False


def test_replay_check_fails_when_an_rx_chunk_is_dropped(fresh_log, tmp_path):
    target = oi_rx_with_bump(fresh_log)
    altered = tmp_path / "dropped.mcap"
    assert (
        rewrite(fresh_log, altered, lambda topic, i, p: None if topic == "/oi/rx" and i == target else p) == 1
    )
    rc, out, _ = replay_check(altered)
    assert rc == 1, out
    assert "/oi/tx" in out or "/planner/event" in out


def test_replay_check_fails_when_a_recorded_command_differs(fresh_log, tmp_path):
    # The other direction: the inputs are intact but the log says a different byte was sent.
    n_tx = sum(1 for _ in read_log(fresh_log, ["/oi/tx"]))
    target = n_tx // 2

    def edit(topic, i, p):
        if topic == "/oi/tx" and i == target:
            data = bytearray(base64.b64decode(p["data"]))
            data[-1] ^= 0x01
            return {**p, "data": base64.b64encode(bytes(data)).decode()}
        return p

    altered = tmp_path / "tx.mcap"
    assert rewrite(fresh_log, altered, edit) == 1
    rc, out, _ = replay_check(altered)
    assert rc == 1, out
    assert f"/oi/tx: first difference at message #{target}" in out


def test_replay_missing_file_exits_2(tmp_path):
    r = hil.run_cli("replay", tmp_path / "nope.mcap", "--check")
    assert r.returncode == 2
    assert "nope.mcap" in r.stderr
    assert "Traceback" not in r.stderr


def test_replay_not_a_log_exits_2(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not an MCAP file\n" * 100)
    r = hil.run_cli("replay", bad, "--check")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "bad.mcap" in r.stderr
    assert "Traceback" not in r.stderr


def test_replay_log_without_metadata_exits_2(fresh_log, tmp_path):
    # A log cut before its metadata (or from another program) cannot be replayed: say so, exit 2.
    src = tmp_path / "src.mcap"
    shutil.copy(fresh_log, src)
    stripped = tmp_path / "nometa.mcap"
    with open(src, "rb") as f_in, open(stripped, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out)
        w.start()
        ids: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
            w.add_message(ids[channel.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    r = hil.run_cli("replay", stripped, "--check")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
