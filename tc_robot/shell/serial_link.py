"""SerialLink: the robot's (or the reel's) serial port on the asyncio loop, with reconnect.

pyserial opens and configures the port (a device, a pseudo-terminal, or a symlink to one, which is
re-resolved on every reconnect); the loop then watches its file descriptor with add_reader, and reads
and writes are non-blocking os.read/os.write, so a slow or vanished device never stalls the loop.
A device that disappears (USB unplugged, pty master closed: EIO, hang-up, EOF) marks the link
disconnected; run() then reopens the same path with exponential back-off.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import time
from collections.abc import Callable

import serial

log = logging.getLogger(__name__)

READ_SIZE = 65536
MAX_PENDING_OUT = 65536  # commands are a few bytes; this much queued means the port is wedged


class SerialLink:
    def __init__(
        self,
        port: str,
        baud: int,
        on_data: Callable[[bytes, float], None],
        *,
        clock: Callable[[], float] = time.monotonic,
        reconnect: bool = True,
        min_backoff: float = 0.1,
        max_backoff: float = 2.0,
    ) -> None:
        if min_backoff <= 0 or max_backoff < min_backoff:
            raise ValueError(f"min_backoff/max_backoff: need 0 < {min_backoff} <= {max_backoff}")
        self.port = port
        self.baud = baud
        self.on_data = on_data
        self.clock = clock
        self.reconnect = reconnect
        self.min_backoff = min_backoff
        self.max_backoff = max_backoff
        self.bytes_in = 0
        self.bytes_out = 0
        self.reconnects = 0
        self.last_error: str | None = None
        self._serial: serial.Serial | None = None
        self._fd: int | None = None
        self._out = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lost: asyncio.Future[None] | None = None
        self._closed = asyncio.Event()
        self._ever_opened = False

    # --- state -----------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._fd is not None

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    # --- lifecycle -------------------------------------------------------------------------------

    async def open(self) -> None:
        """Open the port now; raises OSError (or serial.SerialException) if it cannot be opened."""
        self._loop = asyncio.get_running_loop()
        if self.connected:
            return
        if self._closed.is_set():
            raise RuntimeError("SerialLink: open() after close()")
        self._open_now()

    async def run(self) -> None:
        """Read until close(); reopen with back-off when the device vanishes (if reconnect)."""
        self._loop = asyncio.get_running_loop()
        backoff = self.min_backoff
        while not self._closed.is_set():
            if not self.connected:
                try:
                    self._open_now()
                except (OSError, serial.SerialException) as e:
                    self.last_error = str(e)
                    if not self.reconnect and not self._ever_opened:
                        raise
                    if not self.reconnect:
                        return
                    await self._sleep(backoff)
                    backoff = min(backoff * 2, self.max_backoff)
                    continue
                backoff = self.min_backoff
            assert self._lost is not None
            try:
                await self._lost
            finally:
                self._teardown()
            if not self.reconnect:
                return

    async def close(self) -> None:
        self._closed.set()
        if self._lost is not None and not self._lost.done():
            self._lost.set_result(None)
        self._teardown()

    # --- I/O ---------------------------------------------------------------------------------------

    def write(self, data: bytes) -> bool:
        """Queue `data` for the device; False when not connected (never raises for a lost device)."""
        fd = self._fd
        if fd is None:
            return False
        if not data:
            return True
        if self._out:
            if len(self._out) + len(data) > MAX_PENDING_OUT:
                return False
            self._out += data
            return True
        try:
            n = os.write(fd, data)
        except BlockingIOError:
            n = 0
        except OSError as e:
            self._device_lost(e)
            return False
        self.bytes_out += n
        if n < len(data):
            self._out += data[n:]
            assert self._loop is not None
            self._loop.add_writer(fd, self._on_writable)
        return True

    def _on_writable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            n = os.write(fd, self._out)
        except BlockingIOError:
            return
        except OSError as e:
            self._device_lost(e)
            return
        self.bytes_out += n
        del self._out[:n]
        if not self._out:
            with contextlib.suppress(Exception):
                self._loop.remove_writer(fd)  # type: ignore[union-attr]

    def _on_readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, READ_SIZE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            self._device_lost(e)
            return
        if not data:
            self._device_lost(None)
            return
        t = self.clock()
        self.bytes_in += len(data)
        try:
            self.on_data(data, t)
        except BaseException as e:
            # A bug in the consumer must not be swallowed by the loop's reader machinery:
            # run() re-raises it.
            if self._lost is not None and not self._lost.done():
                self._lost.set_exception(e)
            self._teardown()

    # --- internals ---------------------------------------------------------------------------------

    def _open_now(self) -> None:
        assert self._loop is not None
        ser = serial.Serial(
            self.port, self.baud, bytesize=8, parity="N", stopbits=1, timeout=0, write_timeout=0
        )
        try:
            fd = ser.fileno()
            os.set_blocking(fd, False)
            self._loop.add_reader(fd, self._on_readable)
        except BaseException:
            ser.close()
            raise
        self._serial = ser
        self._fd = fd
        self._out.clear()
        self._lost = self._loop.create_future()
        if self._ever_opened:
            self.reconnects += 1
        self._ever_opened = True
        self.last_error = None
        log.info("serial link %s open at %d baud", self.port, self.baud)

    def _device_lost(self, err: OSError | None) -> None:
        if err is not None and err.errno not in (errno.EIO, errno.ENXIO, errno.ENODEV, errno.EBADF):
            log.warning("serial link %s: %s", self.port, err)
        self.last_error = "end of file" if err is None else (err.strerror or str(err))
        log.info("serial link %s lost: %s", self.port, self.last_error)
        if self._lost is not None and not self._lost.done():
            self._lost.set_result(None)
        self._teardown()

    def _teardown(self) -> None:
        fd, ser = self._fd, self._serial
        self._fd = None
        self._serial = None
        self._out.clear()
        if fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(fd)
            with contextlib.suppress(Exception):
                self._loop.remove_writer(fd)
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()

    async def _sleep(self, seconds: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._closed.wait(), seconds)
