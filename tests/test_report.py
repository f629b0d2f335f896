"""`tc-robot report` on a synthetic run written with the real FlightRecorder."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tc_robot.core import foxglove as fg
from tc_robot.shell.recorder import FlightRecorder
from tc_robot.shell.report import load_run, position_error

D = 0.3
ORIGIN = (-0.15, -0.15)  # S = (0, 0) is the centre of cell (0, 0)
COLS, ROWS = 8, 6


def centre(c: int, r: int) -> tuple[float, float]:
    return ORIGIN[0] + (c + 0.5) * D, ORIGIN[1] + (r + 0.5) * D


def _synthetic_run(log_dir: Path, truth: bool = True, finish: bool = True) -> Path:
    rec = FlightRecorder(log_dir, prefix="synth")
    rec.metadata("config", {"cell_size_m": str(D)})
    states = np.ones((COLS, ROWS), np.uint8)
    states[3:5, 2:4] = 2  # an internal obstacle
    rng = np.random.default_rng(0)
    # Boustrophedon over the free cells, 1 s per cell.
    cells = [(c, r) for r in range(ROWS) for c in (range(COLS) if r % 2 == 0 else range(COLS - 1, -1, -1))]
    cells = [cell for cell in cells if states[cell] != 2]
    t = 0.0
    for k, (c, r) in enumerate(cells):
        for sub in range(5):  # 5 poses per cell
            t = k + sub * 0.2
            x, y = centre(c, r)
            if truth:
                rec.write("/truth/pose", t, fg.pose_in_frame(t, x, y, 0.0))
            rec.write("/ekf/pose", t, fg.pose_in_frame(t, x + 0.03, y, 0.0))  # 3 cm off in x
            rec.write(
                "/ekf/state",
                t,
                {"x": x, "y": y, "theta": 0.0, "cov": [[4e-4, 0, 0], [0, 5e-4, 0], [0, 0, 1e-3]]},
            )
            rec.write_bytes("/oi/rx", t, rng.bytes(12))
        states[c, r] = 3
        rec.write("/grid", t, fg.grid(t, states, ORIGIN, D))
        rec.write("/cable", t, {"points": [[0.0, 0.0], [0.75, 0.45], list(centre(c, r))], "length_m": 2.0})
        rec.write(
            "/status", t, {"coverage": (k + 1) / len(cells), "cells_covered": k + 1, "state": "covering"}
        )
    rec.write("/planner/event", 3.0, {"kind": "split_cell", "cell": [5, 1], "chosen": 1, "stacked": [2]})
    rec.write("/planner/event", 9.0, {"kind": "split_cell", "cell": [2, 4], "chosen": 3, "stacked": []})
    rec.write(
        "/planner/event", 12.0, {"kind": "saddle_line", "obstacle_cell": [3, 2], "cells": [[4, 4], [4, 5]]}
    )
    rec.write("/planner/event", 12.0, {"kind": "sense", "cell": [1, 1], "free": [], "obstacle": []})
    if finish:
        rec.close()
    else:
        rec.flush()  # leave it unfinished, as after kill -9
    return rec.path


def test_load_run_extracts_everything(tmp_path: Path):
    data = load_run(_synthetic_run(tmp_path))
    assert data.grid.shape == (COLS, ROWS) and (data.grid == 3).sum() == COLS * ROWS - 4
    assert (data.grid == 2).sum() == 4 and data.grid[3, 2] == 2
    assert data.origin == pytest.approx(ORIGIN) and data.cell_size == pytest.approx(D)
    assert data.path_topic == "/ekf/pose" and len(data.path) == 5 * (COLS * ROWS - 4)
    assert data.split_cells == [(5, 1), (2, 4)] and data.saddle_lines == [[(4, 4), (4, 5)]]
    assert data.base == (0.0, 0.0) and len(data.cables) == COLS * ROWS - 4
    assert data.coverage() == pytest.approx(1.0)
    err = position_error(data.path, data.truth)
    assert len(err) == len(data.path) and np.allclose(err[:, 1], 0.03)
    assert data.sigma[0, 1] == pytest.approx(0.03)


def test_position_error_interpolates_truth():
    est = np.array([[0.5, 1.0, 0.0], [1.5, 2.0, 0.0], [5.0, 0.0, 0.0]])
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 1.0]])
    err = position_error(est, truth)
    # t=0.5: truth (0.5, 0) -> 0.5; t=1.5: truth (1.5, 0.5) -> hypot(0.5, 0.5); t=5 is outside.
    assert err[:, 0].tolist() == [0.5, 1.5] and err[:, 1] == pytest.approx([0.5, np.hypot(0.5, 0.5)])


def _png_size(p: Path) -> tuple[int, int]:
    head = p.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_cli_writes_two_panels_with_truth_and_one_without(tmp_path: Path):
    with_truth = _synthetic_run(tmp_path / "a")
    out = tmp_path / "report.png"
    r = subprocess.run(
        [sys.executable, "-m", "tc_robot", "report", str(with_truth), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert str(out) in r.stdout and "coverage 100.0%" in r.stdout
    w2, h2 = _png_size(out)

    from tc_robot.cli import main

    no_truth = _synthetic_run(tmp_path / "b", truth=False, finish=False)  # unfinished log too
    out1 = tmp_path / "one.png"
    assert main(["report", str(no_truth), "-o", str(out1), "--cable-instants", "0"]) == 0
    w1, _h1 = _png_size(out1)
    assert w2 > 1.5 * w1 and h2 > 300  # the error panel is there only with truth
    assert main(["report", str(tmp_path / "missing.mcap")]) == 2
