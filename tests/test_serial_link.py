"""SerialLink over real pseudo-terminal pairs: bytes both ways, hang-up, reconnect behind a symlink."""

from __future__ import annotations

import asyncio
import os
import select
import tty

import pytest

from tc_robot.shell.serial_link import SerialLink


def make_pty(link_path) -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    name = os.ttyname(slave)
    os.close(slave)  # the link opens it by path
    tmp = str(link_path) + ".new"
    os.symlink(name, tmp)
    os.replace(tmp, link_path)  # atomically re-point, as udev would
    return master, name


def read_master(master: int, n: int, timeout: float = 2.0) -> bytes:
    out = b""
    while len(out) < n:
        r, _, _ = select.select([master], [], [], timeout)
        if not r:
            break
        out += os.read(master, 4096)
    return out


async def wait_for(cond, timeout: float = 3.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.01)


def test_bytes_both_ways_with_receive_times_and_reconnect(tmp_path):
    link_path = tmp_path / "robot"
    master, _ = make_pty(link_path)
    received: list[tuple[bytes, float]] = []
    ticks = iter(range(1000, 100000))

    async def main() -> None:
        nonlocal master
        link = SerialLink(
            str(link_path),
            115200,
            lambda data, t: received.append((data, t)),
            clock=lambda: float(next(ticks)),
            min_backoff=0.02,
            max_backoff=0.05,
        )
        await link.open()
        assert link.connected
        runner = asyncio.create_task(link.run())

        # robot -> host, with the injected clock as receive time
        os.write(master, bytes([19, 5, 29, 2, 25, 13, 0, 163]))
        await wait_for(lambda: sum(len(d) for d, _ in received) >= 8)
        assert b"".join(d for d, _ in received) == bytes([19, 5, 29, 2, 25, 13, 0, 163])
        assert all(t >= 1000.0 for _, t in received)
        assert link.bytes_in == 8

        # host -> robot
        assert link.write(bytes([128, 131, 145, 0, 100, 0, 100]))
        assert read_master(master, 7) == bytes([128, 131, 145, 0, 100, 0, 100])
        assert link.bytes_out == 7

        # the device vanishes: master closed -> EIO/hang-up on our side
        os.close(master)
        await wait_for(lambda: not link.connected)
        assert link.write(b"\x80") is False  # never raises for a vanished device

        # a new device appears behind the same path
        master, _ = make_pty(link_path)
        await wait_for(lambda: link.connected)
        assert link.reconnects == 1
        received.clear()
        os.write(master, b"\x13\x02\x07\x00\xe4")
        await wait_for(lambda: received)
        assert b"".join(d for d, _ in received) == b"\x13\x02\x07\x00\xe4"
        assert link.write(b"\xad")
        assert read_master(master, 1) == b"\xad"

        await link.close()
        await asyncio.wait_for(runner, 2.0)
        assert not link.connected

    try:
        asyncio.run(main())
    finally:
        os.close(master)


def test_open_missing_port_raises_and_run_keeps_retrying(tmp_path):
    link_path = tmp_path / "absent"

    async def main() -> None:
        link = SerialLink(str(link_path), 115200, lambda d, t: None, min_backoff=0.01, max_backoff=0.02)
        with pytest.raises(OSError):
            await link.open()
        runner = asyncio.create_task(link.run())
        await asyncio.sleep(0.1)
        assert not link.connected and not runner.done()
        assert link.write(b"\x80") is False
        await link.close()
        await asyncio.wait_for(runner, 1.0)

    asyncio.run(main())


def test_a_consumer_exception_surfaces_from_run(tmp_path):
    link_path = tmp_path / "robot"
    master, _ = make_pty(link_path)

    def boom(data: bytes, t: float) -> None:
        raise RuntimeError("parser bug")

    async def main() -> None:
        link = SerialLink(str(link_path), 57600, boom)
        await link.open()
        runner = asyncio.create_task(link.run())
        os.write(master, b"x")
        with pytest.raises(RuntimeError, match="parser bug"):
            await asyncio.wait_for(runner, 2.0)
        assert not link.connected

    try:
        asyncio.run(main())
    finally:
        os.close(master)
