"""The ideal simulation: a planner on a world with perfect motion and perfect local sensing.

The robot jumps cell centre to cell centre (straight moves of D), senses the true state of its four
neighbour cells on every arrival, drags the true cable (core.cable over the world's real polygons
and boundary) and is judged by the referee. This is where the planner's guarantees are tested.
Planner cells are relative to S; world cell = base cell + planner cell.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from tc_robot.core.cable import Cable
from tc_robot.core.grid import FREE, NEIGHBOURS, OBSTACLE
from tc_robot.core.planner.base import make_planner
from tc_robot.emulator.referee import Referee

SPEED_M_S = 0.3  # only to give the referee a plausible sim_time_s


@dataclass
class IdealRun:
    report: dict
    planner: object
    events: list
    decision_s: list[float] = field(default_factory=list)  # wall time of each next_action+arrival
    model_shorter_m: float = 0.0  # worst (true cable - model cable); > 0 would break the guarantee
    bad_moves: int = 0  # non-adjacent steps in actions (must be 0)
    steps: int = 0


def run_ideal(world, planner: str = "tc", *, margin: float = 0.0, max_steps: int | None = None) -> IdealRun:
    free = world.free_cells()
    bc = world.base_cell
    d = world.cell_size
    plan = make_planner(planner, world.base, d, world.cable_length, margin=margin, world=world)
    cable = Cable(world.base, world.obstacles, robot=world.base, boundary=world.boundary)
    ref = Referee(world)
    ref.on_true_pose(0.0, *world.base)
    ref.on_tether(0.0, 0.0, False)

    def wcell(c):
        return (bc[0] + c[0], bc[1] + c[1])

    def is_free(c) -> bool:
        w = wcell(c)
        return world.in_grid(w) and bool(free[w])

    def sense(c) -> dict:
        return {
            (c[0] + dc, c[1] + dr): FREE if is_free((c[0] + dc, c[1] + dr)) else OBSTACLE
            for dc, dr in NEIGHBOURS
        }

    run = IdealRun({}, plan, plan.events)
    limit = max_steps if max_steps is not None else 50 * int(free.sum()) + 1000
    t = 0.0
    t0 = time.perf_counter()
    plan.start()
    plan.on_arrival((0, 0), sense((0, 0)))
    run.decision_s.append(time.perf_counter() - t0)
    here = (0, 0)
    at = world.base  # where the robot stands: a cell centre, or a reach-in stop
    while run.steps < limit:
        t0 = time.perf_counter()
        act = plan.next_action()
        dt = time.perf_counter() - t0
        if act is None:
            run.decision_s.append(dt)
            break
        for c in act.driven():
            # A step is to a neighbour, or a straight leg past cut corners over free floor only.
            if abs(c[0] - here[0]) + abs(c[1] - here[1]) != 1 and not _leg_clear(here, c, is_free):
                run.bad_moves += 1
            if not is_free(c):
                t0 = time.perf_counter()
                plan.on_blocked(here, c)
                dt += time.perf_counter() - t0
                break
            p_from, p_to = at, world.cell_center(wcell(c))
            if c == act.target and act.stop_at is not None:
                p_to = act.stop_at
            t += math.dist(p_from, p_to) / SPEED_M_S
            ref.on_motion(t, p_from, p_to, cable)
            cable.move_to(p_to)
            length = cable.length()
            ref.on_tether(t, length, length > world.cable_length + 1e-9)
            here, at = c, p_to
            run.steps += 1
            t0 = time.perf_counter()
            plan.on_arrival(c, sense(c))
            dt += time.perf_counter() - t0
            run.model_shorter_m = max(run.model_shorter_m, length - plan.cable_length())
        run.decision_s.append(dt)
    pose = at
    run.report = ref.report(t, pose, cable.length())
    return run


def _leg_clear(a, b, is_free) -> bool:
    """Whether the robot's disc (diameter a cell) stays over free cells all along the straight leg
    between the centres of cells a and b (cell units). Sampled a twentieth of a cell apart, and
    apart from the planner's own test: the emulator checks what it is told to drive."""
    n = max(1, math.ceil(20 * math.dist(a, b)))
    r = 0.5 - 1e-6  # touching a neighbour's edge is not entering it
    for k in range(n + 1):
        x = a[0] + (b[0] - a[0]) * k / n
        y = a[1] + (b[1] - a[1]) * k / n
        for i in range(math.floor(x - r + 0.5), math.floor(x + r + 0.5) + 1):
            for j in range(math.floor(y - r + 0.5), math.floor(y + r + 0.5) + 1):
                gx = max(abs(x - i) - 0.5, 0.0)
                gy = max(abs(y - j) - 0.5, 0.0)
                if gx * gx + gy * gy < r * r and not is_free((i, j)):
                    return False
    return True
