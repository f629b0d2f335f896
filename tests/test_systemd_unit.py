"""The systemd unit passes `systemd-analyze verify` with no warning at all; the udev rule is sane.

verify checks that ExecStart/ExecStopPost binaries exist and are executable *where it runs*. The
shipped unit points at /opt/tc-robot/venv (the install location, see docs/systemd.md), which does
not exist on a dev box or in CI, so the test verifies a temporary copy whose two commands point at
this venv's real `tc-robot` script; everything else is byte-for-byte the shipped file.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "tc-robot.service"
RULES = ROOT / "systemd" / "99-irobot.rules"
INSTALLED_BIN = "/opt/tc-robot/venv/bin/tc-robot"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed")


def _local_copy(tmp_path: Path, text: str | None = None) -> Path:
    local_bin = Path(sys.executable).parent / "tc-robot"
    assert local_bin.exists(), "the venv's tc-robot script is missing (pip install -e .)"
    text = UNIT.read_text() if text is None else text
    assert text.count(INSTALLED_BIN) == 2  # ExecStart and ExecStopPost, nothing else replaced
    out = tmp_path / "tc-robot.service"
    out.write_text(text.replace(INSTALLED_BIN, str(local_bin)))
    return out


def _verify(unit: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [ANALYZE, "verify", str(unit)], capture_output=True, text=True, timeout=60, cwd=unit.parent
    )


def _settings(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


@needs_analyze
def test_unit_verifies_without_any_warning(tmp_path: Path):
    r = _verify(_local_copy(tmp_path))
    assert r.returncode == 0 and r.stderr == "" and r.stdout == "", r.stderr + r.stdout


@needs_analyze
def test_verify_check_does_catch_warnings(tmp_path: Path):
    # The gate above must be able to fail: an unknown key is only a warning (rc 0) for systemd.
    bad = UNIT.read_text().replace("[Service]\n", "[Service]\nWatchdogSecs=3s\n")
    r = _verify(_local_copy(tmp_path, bad))
    assert r.stderr != "" and "WatchdogSecs" in r.stderr


@needs_analyze
def test_security_exposure_is_low(tmp_path: Path):
    r = subprocess.run(
        [ANALYZE, "security", "--offline=yes", str(_local_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    m = re.search(r"Overall exposure level for tc-robot.service: ([0-9.]+)", r.stdout)
    assert m, r.stdout[-500:] + r.stderr
    assert float(m.group(1)) <= 2.5


def test_unit_settings_the_daemon_relies_on():
    s = _settings(UNIT.read_text())
    one = {k: v[-1] for k, v in s.items()}
    assert one["Type"] == "notify" and one["NotifyAccess"] == "main"
    assert one["WatchdogSec"] and one["Restart"] == "on-failure"
    assert one["User"] == "tc-robot" and "dialout" in one["SupplementaryGroups"].split()
    assert "PrivateDevices" not in s  # it would hide the serial port
    assert one["DevicePolicy"] == "closed"
    assert "char-ttyUSB rw" in s["DeviceAllow"] and "/dev/irobot rw" in s["DeviceAllow"]
    assert one["LogsDirectory"] == "tc-robot"
    assert one["KillMode"] == "mixed" and one["TimeoutStopSec"]
    assert one["ExecStart"] == (
        f"{INSTALLED_BIN} run --config /etc/tc-robot/config.toml --log-dir ${{LOGS_DIRECTORY}}"
    )
    assert one["ExecStopPost"].lstrip("-") == f"{INSTALLED_BIN} estop --port /dev/irobot"
    assert one["BindsTo"] == "dev-irobot.device"
    from tc_robot.cli import COMMANDS

    assert "estop" in COMMANDS and "run" in COMMANDS


_UDEV_PAIR = re.compile(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(?:,|$)')
_UDEV_KEYS = {"ACTION", "SUBSYSTEM", "ATTRS", "ATTR", "ENV", "SYMLINK", "MODE", "GROUP", "TAG", "GOTO"}
_UDEV_KEYS |= {"LABEL"}


def test_udev_rule_syntax_and_content():
    matched: list[dict[str, str]] = []
    for n, line in enumerate(RULES.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        pos, pairs = 0, {}
        while pos < len(line):
            m = _UDEV_PAIR.match(line, pos)
            assert m, f"99-irobot.rules:{n}: cannot parse at column {pos}: {line[pos:]!r}"
            key, op, value = m.groups()
            assert key.split("{")[0] in _UDEV_KEYS, f"line {n}: unknown key {key}"
            pairs[f"{key}{op}"] = value
            pos = m.end()
        matched.append(pairs)
    robot = [p for p in matched if p.get("SYMLINK+=") == "irobot"]
    ids = {(p["ATTRS{idVendor}=="], p["ATTRS{idProduct}=="]) for p in robot}
    assert ids == {("0403", "6015"), ("0403", "6001")}
    for p in robot:
        assert p["TAG+="] == "systemd" and p["ENV{ID_MM_DEVICE_IGNORE}="] == "1"
        assert p["ATTR{device/latency_timer}="] == "1"
    assert any(p.get("SYMLINK+=") == "tc-reel" and "ATTRS{serial}==" in p for p in matched)
    labels = {p["LABEL="] for p in matched if "LABEL=" in p}
    assert {p["GOTO="] for p in matched if "GOTO=" in p} <= labels
