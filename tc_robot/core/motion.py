"""Motion executor: cell-to-cell moves as Drive Direct wheel speeds, closed-loop on the pose estimate.

Pure: it is given the pose and returns wheel speeds; the controller sends them. The robot turns on
the spot when the heading error is large (so its centre stays on the line between cell centres,
where the planner checked the cable), and drives with proportional heading correction otherwise.
Intermediate way-points are passed without stopping; the last one is approached slowly and ends
in a stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Point = tuple[float, float]


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True)
class MotionConfig:
    cruise_mm_s: float = 250.0  # straight-line speed between cells
    approach_mm_s: float = 60.0  # speed floor near the final way-point
    turn_mm_s: float = 180.0  # wheel speed when turning on the spot
    min_turn_mm_s: float = 25.0
    k_heading: float = 2.5  # rad/s of turn per rad of heading error while driving
    k_turn: float = 300.0  # mm/s of wheel speed per rad of error when turning on the spot
    turn_in_place_rad: float = 0.30  # above this heading error, stop and turn
    resume_drive_rad: float = 0.08  # turn on the spot until the error is below this
    pass_tol_m: float = 0.06  # an intermediate way-point counts as passed within this
    arrive_tol_m: float = 0.02  # the final way-point is reached within this
    heading_tol_rad: float = 0.04  # a pure turn ends within this
    slow_radius_m: float = 0.15  # start slowing this far from the final way-point
    k_cross: float = 10.0  # rad of heading correction per metre of cross-track error (atan)
    reverse_max_m: float = 0.20  # a final way-point this close and behind is reached in reverse
    reverse_mm_s: float = 60.0


@dataclass
class MotionExecutor:
    wheel_base_m: float
    max_wheel_mm_s: float = 500.0
    config: MotionConfig = field(default_factory=MotionConfig)
    _points: list[Point] = field(default_factory=list)
    _heading_goal: float | None = None
    _turning: bool = False
    _passed: int = 0
    _reverse_ok: bool = True
    _leg_start: Point | None = None

    @property
    def idle(self) -> bool:
        return not self._points and self._heading_goal is None

    @property
    def remaining(self) -> list[Point]:
        return list(self._points)

    @property
    def passed(self) -> int:
        """Way-points passed since the last follow() (the controller reports cells entered)."""
        return self._passed

    def follow(self, points: list[Point], *, start: Point | None = None, reverse_ok: bool = True) -> None:
        """Drive through `points`, holding the straight legs start -> points[0] -> points[1] ...

        `start` is where the first leg begins (the centre of the cell the robot is in): the robot
        steers back onto the line between cell centres, which is where the planner checked the
        cable and where the walls are furthest. reverse_ok lets a short final leg behind the
        robot be backed.
        """
        self._reverse_ok = reverse_ok
        self._leg_start = start
        self._points = list(points)
        self._heading_goal = None
        self._turning = False
        self._passed = 0

    def turn_to(self, heading: float) -> None:
        self._points = []
        self._heading_goal = wrap_angle(heading)
        self._passed = 0

    def cancel(self) -> None:
        self._points = []
        self._heading_goal = None
        self._turning = False

    def step(self, x: float, y: float, theta: float) -> tuple[tuple[int, int], bool]:
        """Wheel speeds (right, left) in mm/s for this pose, and whether the goal was just reached."""
        c = self.config
        if self._heading_goal is not None:
            err = wrap_angle(self._heading_goal - theta)
            if abs(err) <= c.heading_tol_rad:
                self._heading_goal = None
                return (0, 0), True
            return self._spin(err), False
        if not self._points:
            return (0, 0), False
        # Pass intermediate way-points we are close to, or have overshot along the path.
        while len(self._points) > 1:
            px, py = self._points[0]
            nx, ny = self._points[1]
            d = math.hypot(px - x, py - y)
            sx, sy = nx - px, ny - py
            beyond = (x - px) * sx + (y - py) * sy > 0.0
            if self._turns_at(px, py, sx, sy):
                # A corner of the path: reach it before turning. Cutting it would take the body
                # round the inside of the corner, which is where obstacles are.
                passed = d <= 1.5 * c.arrive_tol_m
            else:
                passed = d <= c.pass_tol_m or (beyond and d <= 0.5 * math.hypot(sx, sy))
            if passed:
                self._leg_start = self._points.pop(0)
                self._passed += 1
            else:
                break
        tx, ty = self._points[0]
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        last = len(self._points) == 1
        if last and dist <= c.arrive_tol_m:
            self._points.pop(0)
            self._passed += 1
            self._turning = False
            return (0, 0), True
        err = wrap_angle(math.atan2(dy, dx) - theta)
        if last and dist < 0.05 and self._reverse_ok:
            # Close to the goal a heading error means we are beside it, not pointed away: creep
            # forward or back along the heading instead of spinning around it.
            along = dx * math.cos(theta) + dy * math.sin(theta)
            if abs(along) <= c.arrive_tol_m:
                self._points.pop(0)
                self._passed += 1
                return (0, 0), True
            v = math.copysign(c.approach_mm_s * 0.5, along)
            return self._wheels(v, 0.0), False
        if (
            self._reverse_ok
            and last
            and dist <= c.reverse_max_m
            and abs(err) > math.pi - c.turn_in_place_rad
            and not self._turning
        ):
            # Backing off a bump: reverse onto the point rather than turning round against the
            # obstacle.
            back_err = wrap_angle(err - math.pi)
            v = -max(c.approach_mm_s * 0.5, min(c.reverse_mm_s, c.cruise_mm_s * dist / c.slow_radius_m))
            return self._wheels(v, c.k_heading * back_err), False
        if self._turning:
            if abs(err) <= c.resume_drive_rad:
                self._turning = False
            else:
                return self._spin(err), False
        elif abs(err) > c.turn_in_place_rad:
            self._turning = True
            return self._spin(err), False
        v = c.cruise_mm_s
        if last:
            v = max(c.approach_mm_s, min(v, c.cruise_mm_s * dist / c.slow_radius_m))
        v *= max(0.2, math.cos(err))
        if self._leg_start is not None and dist > c.slow_radius_m / 3:
            # Cross-track control: aim back onto the leg's line, not straight at its end point.
            sx, sy = self._leg_start
            lx, ly = tx - sx, ty - sy
            n = math.hypot(lx, ly)
            if n > 1e-6:
                e = (lx * (y - sy) - ly * (x - sx)) / n  # > 0: left of the line
                err = wrap_angle(math.atan2(ly, lx) - math.atan(c.k_cross * e) - theta)
        w = c.k_heading * err  # rad/s
        return self._wheels(v, w), False

    def _turns_at(self, px: float, py: float, sx: float, sy: float) -> bool:
        """Whether the path bends at way-point (px, py) (more than ~20 degrees)."""
        if self._leg_start is None:
            return False
        lx, ly = px - self._leg_start[0], py - self._leg_start[1]
        n1, n2 = math.hypot(lx, ly), math.hypot(sx, sy)
        if n1 < 1e-9 or n2 < 1e-9:
            return False
        return (lx * sx + ly * sy) / (n1 * n2) < math.cos(math.radians(20))

    def _spin(self, err: float) -> tuple[int, int]:
        c = self.config
        s = max(c.min_turn_mm_s, min(c.turn_mm_s, c.k_turn * abs(err)))
        s = math.copysign(s, err)  # positive error: turn left (counter-clockwise)
        return self._clamp(s, -s)

    def _wheels(self, v_mm_s: float, w_rad_s: float) -> tuple[int, int]:
        half = 0.5 * self.wheel_base_m * 1000.0 * w_rad_s
        return self._clamp(v_mm_s + half, v_mm_s - half)

    def _clamp(self, right: float, left: float) -> tuple[int, int]:
        m = self.max_wheel_mm_s
        scale = max(1.0, abs(right) / m, abs(left) / m)
        return int(round(right / scale)), int(round(left / scale))
