"""Transports that carry the emulator's bytes: pseudo-terminals, a real serial port, or memory.

- PtyTransport: os.openpty in raw mode, non-blocking master; an optional symlink (`--pty-link`)
  points at the slave, and survives unplug/replug (a new pty behind the same link).
- SerialPortTransport: a real device through pyserial, for a bench set-up with a second computer.
- InMemoryLink + VirtualClock: the host side of both ports in memory on a virtual clock, for fast
  runs that still carry every byte through the codecs.

Only the pty/serial classes do I/O; nothing here interprets the bytes.
"""

from __future__ import annotations

import contextlib
import math
import os
import termios
import tty
from dataclasses import dataclass, field

_SPEEDS = {
    rate: getattr(termios, f"B{rate}")
    for rate in (300, 600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)
    if hasattr(termios, f"B{rate}")
}


@dataclass
class TransportStats:
    bytes_in: int = 0
    bytes_out: int = 0
    dropped_out: int = 0  # bytes lost because nobody read the port (its buffer was full)
    reopens: int = 0


class PtyTransport:
    """One emulated serial port: the emulator holds the master, the host opens the slave path."""

    def __init__(self, link: str | None = None, baud: int = 115200) -> None:
        self.link = os.path.abspath(link) if link else None
        self.baud = baud
        self.stats = TransportStats()
        self.master: int | None = None
        self.slave: int | None = None
        self.path = ""
        self._open()

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        self.path = os.ttyname(slave)
        self._set_speed(self.baud)
        if self.link:
            # Replace atomically so a host polling the link never sees it missing mid-replug.
            tmp = f"{self.link}.{os.getpid()}.tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)

    @property
    def name(self) -> str:
        """The path a host should open: the link if there is one, else the slave device."""
        return self.link or self.path

    @property
    def connected(self) -> bool:
        return self.master is not None

    def fileno(self) -> int:
        if self.master is None:
            raise OSError("pty is unplugged")
        return self.master

    def read(self) -> bytes:
        if self.master is None:
            return b""
        chunks = []
        while True:
            try:
                data = os.read(self.master, 65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # EIO: no slave open (we keep one, so this is rare)
                break
            if not data:
                break
            chunks.append(data)
        out = b"".join(chunks)
        self.stats.bytes_in += len(out)
        return out

    def write(self, data: bytes) -> int:
        """Write what the pty takes; the rest is lost like bytes on a UART nobody reads."""
        if self.master is None or not data:
            return 0
        view = memoryview(data)
        sent = 0
        while sent < len(view):
            try:
                n = os.write(self.master, view[sent:])
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            sent += n
        self.stats.bytes_out += sent
        self.stats.dropped_out += len(data) - sent
        return sent

    def set_baud(self, rate: int) -> None:
        """Record the new rate on the pty (a pty has no real line speed; hosts can read it back)."""
        self.baud = rate
        self._set_speed(rate)

    def _set_speed(self, rate: int) -> None:
        speed = _SPEEDS.get(rate)
        if speed is None or self.slave is None:
            return
        attrs = termios.tcgetattr(self.slave)
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)

    def unplug(self) -> None:
        """The cable is pulled: the device disappears (master closed, link removed)."""
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.link)

    def replug(self) -> None:
        """A new pty behind the same link path (the device number usually changes)."""
        if self.master is None:
            self._open()
            self.stats.reopens += 1

    def close(self) -> None:
        self.unplug()


class SerialPortTransport:
    """A real serial device (e.g. a USB adapter wired to a second computer's port)."""

    def __init__(self, port: str, baud: int = 115200) -> None:
        import serial  # only the bench set-up needs pyserial in the emulator

        self._serial_mod = serial
        self.port = port
        self.baud = baud
        self.stats = TransportStats()
        self.ser = None
        self._open()

    def _open(self) -> None:
        self.ser = self._serial_mod.Serial(self.port, self.baud, timeout=0, write_timeout=0)

    @property
    def name(self) -> str:
        return self.port

    @property
    def path(self) -> str:
        return self.port

    @property
    def connected(self) -> bool:
        return self.ser is not None

    def fileno(self) -> int:
        if self.ser is None:
            raise OSError("serial port is closed")
        return self.ser.fileno()

    def read(self) -> bytes:
        if self.ser is None:
            return b""
        data = self.ser.read(65536)
        self.stats.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> int:
        if self.ser is None or not data:
            return 0
        try:
            n = self.ser.write(data) or 0
        except self._serial_mod.SerialTimeoutException:
            n = 0
        self.stats.bytes_out += n
        self.stats.dropped_out += len(data) - n
        return n

    def set_baud(self, rate: int) -> None:
        self.baud = rate
        if self.ser is not None:
            self.ser.baudrate = rate

    def unplug(self) -> None:
        # A real device cannot vanish on request; closing it makes the line go silent both ways.
        if self.ser is not None:
            self.ser.close()
            self.ser = None

    def replug(self) -> None:
        if self.ser is None:
            self._open()
            self.stats.reopens += 1

    def close(self) -> None:
        self.unplug()


class VirtualClock:
    """Simulated time that only moves when told to; never backwards."""

    def __init__(self, t0: float = 0.0) -> None:
        self.now = float(t0)

    def advance_to(self, t: float) -> float:
        if t < self.now:
            raise ValueError(f"t: {t} is before the clock's {self.now}")
        self.now = float(t)
        return self.now


@dataclass
class LinkStats:
    to_robot: int = 0
    from_robot: int = 0
    from_reel: int = 0
    baud_changes: list[tuple[float, int]] = field(default_factory=list)


class InMemoryLink:
    """The host's ends of the robot's and the reel's ports, joined to a Simulation in memory.

    Typical loop (the daemon's fast full-stack sim)::

        link = InMemoryLink(sim)
        while not done:
            t, oi, teth = link.step(deadline=next_timer)
            cmds = ctl.on_oi_rx(oi, t) + ctl.on_tether_rx(teth, t) + ...
            for c in cmds: link.write(c)
    """

    def __init__(self, sim, clock: VirtualClock | None = None) -> None:
        self.sim = sim
        self.clock = clock or VirtualClock(sim.now)
        self.stats = LinkStats()
        self.baud = sim.oi.baud
        sim.oi.on_baud = self._on_baud

    def _on_baud(self, rate: int) -> None:
        # No line speed in memory: the change is recorded (the host must change its side too).
        self.baud = rate
        self.stats.baud_changes.append((self.clock.now, rate))

    @property
    def now(self) -> float:
        return self.clock.now

    def write(self, data: bytes, t: float | None = None) -> None:
        """Host -> robot bytes at time t (default: the clock's now)."""
        if t is not None:
            self.clock.advance_to(t)
        self.stats.to_robot += len(data)
        self.sim.receive_oi(data, self.clock.now)

    def advance(self, t: float) -> tuple[bytes, bytes]:
        self.clock.advance_to(t)
        oi, teth = self.sim.advance(t)
        self.stats.from_robot += len(oi)
        self.stats.from_reel += len(teth)
        return oi, teth

    def next_event_time(self) -> float:
        return self.sim.next_event_time()

    def step(self, deadline: float = math.inf) -> tuple[float, bytes, bytes]:
        """Jump to the next output (or the deadline, whichever is first) and return it."""
        t = self.sim.next_event_time()
        if deadline < t:
            t = deadline
        if not math.isfinite(t):
            raise ValueError("deadline: nothing is due and no deadline was given")
        if t < self.clock.now:
            t = self.clock.now
        oi, teth = self.advance(t)
        return t, oi, teth
