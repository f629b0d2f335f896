"""sd_notify without a dependency: datagrams to $NOTIFY_SOCKET (systemd Type=notify).

Every function returns False (and does nothing) outside systemd, i.e. when NOTIFY_SOCKET is unset,
so the daemon calls them unconditionally. Send errors are swallowed and reported as False: a
missing supervisor must never take down the control loop.
"""

from __future__ import annotations

import os
import socket

__all__ = [
    "notify",
    "ready",
    "status",
    "watchdog",
    "stopping",
    "extend_timeout",
    "watchdog_interval_s",
    "Notifier",
]


def _address(env: dict[str, str] | os._Environ[str]) -> str | None:
    path = env.get("NOTIFY_SOCKET")
    if not path:
        return None
    if path.startswith("@"):
        return "\0" + path[1:]  # abstract namespace
    if path.startswith("/"):
        return path
    return None  # e.g. vsock:...; not used on a Pi


def notify(message: str, *, env: dict[str, str] | None = None) -> bool:
    """Send one notification (newline-separated KEY=VALUE lines); True if it was sent."""
    addr = _address(os.environ if env is None else env)
    if addr is None:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
            s.connect(addr)
            s.sendall(message.encode())
        return True
    except OSError:
        return False


def _one_line(text: str) -> str:
    return " ".join(str(text).split())  # STATUS= is one line; a newline would start a new key


def ready(status_text: str | None = None) -> bool:
    msg = "READY=1" if status_text is None else f"READY=1\nSTATUS={_one_line(status_text)}"
    return notify(msg)


def status(text: str) -> bool:
    return notify(f"STATUS={_one_line(text)}")


def watchdog() -> bool:
    return notify("WATCHDOG=1")


def stopping(status_text: str | None = None) -> bool:
    msg = "STOPPING=1" if status_text is None else f"STOPPING=1\nSTATUS={_one_line(status_text)}"
    return notify(msg)


def extend_timeout(seconds: float) -> bool:
    """Ask for more time to start or stop (e.g. recovering a large log before READY)."""
    return notify(f"EXTEND_TIMEOUT_USEC={int(seconds * 1e6)}")


def watchdog_interval_s(env: dict[str, str] | None = None, pid: int | None = None) -> float | None:
    """Half of WatchdogSec (how often to ping, per sd_watchdog_enabled(3)), or None if the
    watchdog is off or meant for another process (WATCHDOG_PID set and not ours)."""
    e = os.environ if env is None else env
    try:
        usec = int(e.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    if usec <= 0:
        return None
    wpid = e.get("WATCHDOG_PID")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return usec / 2e6


class Notifier:
    """Convenience for the daemon: remembers the watchdog interval and rate-limits pings.

    The daemon calls ``maybe_ping(now, healthy)`` from its control loop; the ping is sent only when
    the loop reports itself healthy, so a stuck loop lets systemd's watchdog fire."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self._env = env
        self.interval_s = watchdog_interval_s(env)
        self.enabled = _address(os.environ if env is None else env) is not None
        self._last_ping = -1e18

    def maybe_ping(self, now: float, healthy: bool) -> bool:
        if not healthy or self.interval_s is None or now - self._last_ping < self.interval_s:
            return False
        self._last_ping = now
        return notify("WATCHDOG=1", env=self._env)
