"""Draw a run from its flight-recorder log, like the paper's Fig. 6 panels.

Map panel: the last known grid (/grid: unknown, free, covered, obstacle), the path (/ekf/pose, else
/odom), the cable at the end and at a few instants (/cable), split cells and saddle lines
(/planner/event), and S. With ground truth (/truth/pose, emulator runs) the true path is drawn too
and a second panel shows the position error over time (with the EKF's sigma_xy when logged).
Works on unfinished logs (read_log scans them linearly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tc_robot.core.foxglove import grid_states
from tc_robot.shell.logread import read_log

Cell = tuple[int, int]
POSE_TOPICS = ("/ekf/pose", "/odom")


@dataclass
class RunData:
    source: str
    grid: np.ndarray | None = None  # uint8 [col, row]
    origin: tuple[float, float] = (0.0, 0.0)  # lower-left corner of cell (0, 0)
    cell_size: float = 1.0
    path_topic: str | None = None
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # rows: t, x, y
    truth: np.ndarray | None = None  # rows: t, x, y
    sigma: np.ndarray | None = None  # rows: t, sigma_xy (from /ekf/state cov)
    cables: list[tuple[float, list[tuple[float, float]]]] = field(default_factory=list)
    split_cells: list[Cell] = field(default_factory=list)
    saddle_lines: list[list[Cell]] = field(default_factory=list)
    base: tuple[float, float] | None = None
    status: dict[str, Any] | None = None  # last /status
    referee: dict[str, Any] | None = None

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        return (
            self.origin[0] + (cell[0] + 0.5) * self.cell_size,
            self.origin[1] + (cell[1] + 0.5) * self.cell_size,
        )

    def coverage(self) -> float | None:
        for src in (self.referee, self.status):
            if src and isinstance(src.get("coverage"), int | float):
                return float(src["coverage"])
        return None


def _xy(payload: dict[str, Any]) -> tuple[float, float]:
    p = payload["pose"]["position"]
    return float(p["x"]), float(p["y"])


def load_run(log_path: str | Path) -> RunData:
    topics = [*POSE_TOPICS, "/truth/pose", "/grid", "/cable", "/planner/event", "/status"]
    topics += ["/referee", "/ekf/state", "/scene"]
    data = RunData(source=str(log_path))
    poses: dict[str, list[tuple[float, float, float]]] = {t: [] for t in (*POSE_TOPICS, "/truth/pose")}
    sigma: list[tuple[float, float]] = []
    last_grid: dict[str, Any] | None = None
    scene_base: tuple[float, float] | None = None
    for m in read_log(log_path, topics=topics):
        p = m.payload
        try:
            if m.topic in poses:
                poses[m.topic].append((m.t, *_xy(p)))
            elif m.topic == "/grid":
                last_grid = p
            elif m.topic == "/cable":
                pts = [(float(a), float(b)) for a, b in p.get("points", [])]
                if pts:
                    data.cables.append((m.t, pts))
            elif m.topic == "/planner/event":
                kind = p.get("kind")
                if kind == "split_cell" and p.get("cell") is not None:
                    data.split_cells.append((int(p["cell"][0]), int(p["cell"][1])))
                elif kind == "saddle_line":
                    data.saddle_lines.append([(int(c[0]), int(c[1])) for c in p.get("cells", [])])
            elif m.topic == "/status":
                data.status = p
            elif m.topic == "/referee":
                data.referee = p
            elif m.topic == "/ekf/state" and p.get("cov") is not None:
                cov = p["cov"]
                sigma.append((m.t, math.sqrt(max(0.0, float(cov[0][0]) + float(cov[1][1])))))
            elif m.topic == "/scene":
                for ent in p.get("entities", []):
                    if ent.get("id") == "base" and ent.get("spheres"):
                        pos = ent["spheres"][0]["pose"]["position"]
                        scene_base = (float(pos["x"]), float(pos["y"]))
        except (KeyError, TypeError, ValueError, IndexError):
            continue  # one malformed message must not stop the report
    if last_grid is not None:
        data.grid = grid_states(last_grid)
        data.origin = _xy(last_grid)
        data.cell_size = float(last_grid["cell_size"]["x"])
    for topic in POSE_TOPICS:
        if poses[topic]:
            data.path_topic, data.path = topic, np.array(poses[topic], dtype=float)
            break
    if poses["/truth/pose"]:
        data.truth = np.array(poses["/truth/pose"], dtype=float)
    if sigma:
        data.sigma = np.array(sigma, dtype=float)
    # S: the cable starts at S; else the scene's base marker.
    data.base = data.cables[0][1][0] if data.cables else scene_base
    return data


def position_error(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Rows (t, |est - truth|) at the estimate's times, truth interpolated linearly in time."""
    if len(est) == 0 or truth is None or len(truth) == 0:
        return np.zeros((0, 2))
    order = np.argsort(truth[:, 0], kind="stable")
    tt, tx, ty = truth[order, 0], truth[order, 1], truth[order, 2]
    inside = (est[:, 0] >= tt[0]) & (est[:, 0] <= tt[-1])
    e = est[inside]
    dx = e[:, 1] - np.interp(e[:, 0], tt, tx)
    dy = e[:, 2] - np.interp(e[:, 0], tt, ty)
    return np.column_stack([e[:, 0], np.hypot(dx, dy)])


# Colours per cell state: unknown, free, obstacle, covered.
STATE_COLORS = ["#d9d9d9", "#ffffff", "#303030", "#a8dba8"]


def draw_report(data: RunData, out: str | Path, cable_instants: int = 3, dpi: int = 120) -> Path:
    import matplotlib

    matplotlib.use("Agg")  # headless: the service and CI have no display
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    has_truth = data.truth is not None and len(data.truth) > 0
    fig, axes = plt.subplots(
        1, 2 if has_truth else 1, figsize=(13, 6) if has_truth else (7, 6.5), squeeze=False
    )
    ax = axes[0][0]
    handles: list[Any] = []
    if data.grid is not None:
        cols, rows = data.grid.shape
        x0, y0, d = data.origin[0], data.origin[1], data.cell_size
        ax.imshow(
            np.clip(data.grid.T, 0, 3),
            origin="lower",
            extent=(x0, x0 + cols * d, y0, y0 + rows * d),
            cmap=ListedColormap(STATE_COLORS),
            vmin=-0.5,
            vmax=3.5,
            interpolation="nearest",
        )
        # Cell borders help count cells the way the paper's figures do.
        ax.set_xticks(x0 + d * np.arange(cols + 1), minor=True)
        ax.set_yticks(y0 + d * np.arange(rows + 1), minor=True)
        ax.grid(which="minor", color="#bbbbbb", linewidth=0.3)
        ax.set_axisbelow(False)
        handles += [
            Patch(facecolor=STATE_COLORS[3], edgecolor="#888", label="covered"),
            Patch(facecolor=STATE_COLORS[2], label="obstacle"),
            Patch(facecolor=STATE_COLORS[1], edgecolor="#888", label="free, not covered"),
        ]
    if data.cables and cable_instants > 0 and len(data.cables) > 1:
        idx = np.linspace(0, len(data.cables) - 1, cable_instants + 2)[1:-1].astype(int)
        for i in sorted(set(idx.tolist())):
            t, pts = data.cables[i]
            a = np.array(pts)
            ax.plot(a[:, 0], a[:, 1], color="#ff9900", lw=1.0, alpha=0.45, ls="--")
            ax.annotate(f"t={t:.0f}s", a[-1], fontsize=7, color="#b36b00")
        handles.append(Line2D([], [], color="#ff9900", lw=1.0, ls="--", alpha=0.6, label="cable (earlier)"))
    if has_truth:
        ax.plot(data.truth[:, 1], data.truth[:, 2], color="black", lw=1.0, ls=":", label="true path")
        handles.append(Line2D([], [], color="black", lw=1.0, ls=":", label="true path"))
    if len(data.path):
        label = "estimated path" if data.path_topic == "/ekf/pose" else "odometry path"
        ax.plot(data.path[:, 1], data.path[:, 2], color="#1f5fbf", lw=1.1, label=label)
        handles.append(Line2D([], [], color="#1f5fbf", lw=1.1, label=f"{label} ({data.path_topic})"))
    if data.cables:
        a = np.array(data.cables[-1][1])
        ax.plot(a[:, 0], a[:, 1], color="#ff7f00", lw=2.5, marker="o", ms=3)
        handles.append(Line2D([], [], color="#ff7f00", lw=2.5, label="cable at the end"))
    for line in data.saddle_lines:
        if line:
            a = np.array([data.cell_center(c) for c in line])
            ax.plot(a[:, 0], a[:, 1], color="#0066ff", lw=2.0, marker="s", ms=4, alpha=0.8)
    if data.saddle_lines:
        handles.append(Line2D([], [], color="#0066ff", lw=2.0, marker="s", ms=4, label="saddle line"))
    if data.split_cells:
        a = np.array([data.cell_center(c) for c in data.split_cells])
        ax.scatter(a[:, 0], a[:, 1], marker="D", s=50, color="#d6007a", zorder=5)
        handles.append(Line2D([], [], color="#d6007a", marker="D", ls="", label="split cell"))
    if data.base is not None:
        bx, by = data.base
        ax.scatter([bx], [by], marker="*", s=260, color="#10a010", edgecolor="k", zorder=6)
        ax.annotate("S", data.base, xytext=(6, 6), textcoords="offset points", fontsize=12, weight="bold")
        handles.append(Line2D([], [], color="#10a010", marker="*", ms=12, ls="", label="base S"))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    cov = data.coverage()
    title = Path(data.source).name + (f" — coverage {100 * cov:.1f}%" if cov is not None else "")
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)

    if has_truth:
        ax2 = axes[0][1]
        err = position_error(data.path, data.truth)
        if len(err):
            ax2.plot(err[:, 0], err[:, 1] * 100, color="#c0392b", lw=1.0, label="|estimate − truth|")
            ax2.axhline(np.median(err[:, 1]) * 100, color="#c0392b", lw=0.6, ls="--", label="median")
        if data.sigma is not None:
            ax2.plot(data.sigma[:, 0], data.sigma[:, 1] * 100, color="#555", lw=0.8, label="EKF σxy")
        top = max(
            [float(err[:, 1].max()) if len(err) else 0.0]
            + ([float(data.sigma[:, 1].max())] if data.sigma is not None else [])
        )
        ax2.set_ylim(0.0, max(1.0, 120 * top))  # cm, from zero: a constant error must not look noisy
        ax2.ticklabel_format(axis="y", useOffset=False)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("position error [cm]")
        ax2.set_title(f"position error ({data.path_topic} vs /truth/pose)", fontsize=10)
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def make_report(log_path: str | Path, out: str | Path, cable_instants: int = 3) -> Path:
    return draw_report(load_run(log_path), out, cable_instants=cable_instants)
