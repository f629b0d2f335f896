"""sd_notify against a fake NOTIFY_SOCKET (path and abstract), in-process and from a real child."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tc_robot.shell import notify


def _server(addr: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(addr)
    s.settimeout(5.0)
    return s


def _drain(s: socket.socket, timeout: float = 0.2) -> list[str]:
    out, s_timeout = [], s.gettimeout()
    s.settimeout(timeout)
    try:
        while True:
            out.append(s.recv(4096).decode())
    except TimeoutError:
        pass
    finally:
        s.settimeout(s_timeout)
    return out


def test_unset_socket_returns_false(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert notify.ready() is False
    assert notify.status("x") is False and notify.watchdog() is False and notify.stopping() is False


@pytest.mark.parametrize("abstract", [False, True])
def test_datagrams_on_path_and_abstract_socket(tmp_path: Path, monkeypatch, abstract: bool):
    if abstract:
        name = f"tc-robot-test-{os.getpid()}-{time.monotonic_ns()}"
        srv, env_value = _server("\0" + name), "@" + name
    else:
        path = str(tmp_path / "notify.sock")
        srv, env_value = _server(path), path
    monkeypatch.setenv("NOTIFY_SOCKET", env_value)
    with srv:
        assert notify.ready("connected, coverage 0%")
        assert notify.status("coverage 42%\ncells 10/24")  # one line only
        assert notify.watchdog()
        assert notify.extend_timeout(2.5)
        assert notify.stopping()
        got = _drain(srv)
    assert got == [
        "READY=1\nSTATUS=connected, coverage 0%",
        "STATUS=coverage 42% cells 10/24",
        "WATCHDOG=1",
        "EXTEND_TIMEOUT_USEC=2500000",
        "STOPPING=1",
    ]


def test_dead_socket_is_not_an_error(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens.sock"))
    assert notify.ready() is False


def test_watchdog_interval():
    me = os.getpid()
    assert notify.watchdog_interval_s({}) is None
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "3000000"}) == 1.5
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(me)}) == 1.5
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(me + 1)}) is None
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "soon"}) is None
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "0"}) is None


def test_notifier_pings_only_when_healthy_and_due(tmp_path: Path):
    path = str(tmp_path / "n.sock")
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}
    with _server(path) as srv:
        n = notify.Notifier(env)
        assert n.enabled and n.interval_s == 0.5
        assert n.maybe_ping(10.0, healthy=True)
        assert not n.maybe_ping(10.2, healthy=True)  # not due yet
        assert not n.maybe_ping(10.6, healthy=False)  # due, but the loop is stuck
        assert n.maybe_ping(10.7, healthy=True)
        assert _drain(srv) == ["WATCHDOG=1", "WATCHDOG=1"]
    assert notify.Notifier({}).maybe_ping(0.0, True) is False


CHILD = textwrap.dedent(
    """
    import signal, sys, time
    from tc_robot.shell import notify
    stop = False
    def on_term(signum, frame):
        global stop
        stop = True
    signal.signal(signal.SIGTERM, on_term)
    n = notify.Notifier()
    assert n.interval_s == 0.1, n.interval_s
    notify.ready("coverage 0%")
    while not stop:
        n.maybe_ping(time.monotonic(), healthy=True)
        time.sleep(0.01)
    notify.stopping("stopping: wheels off")
    sys.exit(0)
    """
)


def test_child_process_ready_watchdog_stopping_on_sigterm(tmp_path: Path):
    path = str(tmp_path / "sd.sock")
    with _server(path) as srv:
        env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"}
        proc = subprocess.Popen([sys.executable, "-c", CHILD], env=env)
        assert srv.recv(4096).decode() == "READY=1\nSTATUS=coverage 0%"
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        rest = _drain(srv)
    assert rest[-1] == "STOPPING=1\nSTATUS=stopping: wheels off"
    pings = rest[:-1]
    assert set(pings) == {"WATCHDOG=1"} and 3 <= len(pings) <= 8  # every ~0.1 s for ~0.5 s
