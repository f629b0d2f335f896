"""Local sensing of the four neighbour cells from the robot's range-like sensors.

The Create 2's light bumper is six short-range IR sensors looking out of the bumper; the Create 1
has only the bumper and the wall sensor. A sensor ray that ends inside a neighbour cell (its
signal says an obstacle is that close) marks the cell blocked; a ray that crosses a neighbour cell
and sees nothing up to where it leaves the cell (or up to its range) marks it free. Everything
here is geometry on the pose estimate; the controller decides when to look.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]
Cell = tuple[int, int]


@dataclass(frozen=True)
class RangeSensor:
    name: str
    angle_rad: float  # from the heading, counter-clockwise
    packet: int  # analog signal packet id
    bit_mask: int  # bit in the digital packet (45 for the light bumper)


@dataclass(frozen=True)
class SensorGeometry:
    """Where the robot's short-range sensors look and how their signal maps to distance.

    signal ≈ full_scale · exp(-gap / scale_m), gap measured from the bumper (radius r) outwards,
    visible up to range_m. The defaults describe the Create 2's light bumper; a calibration run can
    refine scale_m for the floor and walls at hand.
    """

    sensors: tuple[RangeSensor, ...]
    bumper_radius_m: float
    range_m: float = 0.25
    scale_m: float = 0.040
    full_scale: float = 4095.0
    min_signal: float = 20.0  # below this the reading is noise, not an obstacle
    match_rad: float = math.radians(25)  # a sensor serves a neighbour within this of its bearing

    def gap(self, signal: float) -> float:
        if signal < self.min_signal:
            return math.inf
        return max(0.0, -self.scale_m * math.log(min(signal, self.full_scale) / self.full_scale))


def create2_light_bumper(bumper_radius_m: float) -> SensorGeometry:
    names = ("left", "front_left", "center_left", "center_right", "front_right", "right")
    angles = (72.0, 45.0, 15.0, -15.0, -45.0, -72.0)
    sensors = tuple(
        RangeSensor(n, math.radians(a), 46 + i, 1 << i)
        for i, (n, a) in enumerate(zip(names, angles, strict=True))
    )
    return SensorGeometry(sensors=sensors, bumper_radius_m=bumper_radius_m)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sensors_for(geom: SensorGeometry, heading: float, direction: float) -> list[RangeSensor]:
    """Sensors whose ray points within match_rad of `direction` (world angle) at this heading."""
    rel = _wrap(direction - heading)
    return [s for s in geom.sensors if abs(_wrap(s.angle_rad - rel)) <= geom.match_rad]


def _exit_distance(
    px: float, py: float, ux: float, uy: float, cell_lo: Point, d: float
) -> tuple[float, float]:
    """Entry and exit distances of the ray p + s·u through the square [lo, lo + d]²."""
    t0, t1 = -math.inf, math.inf
    for p, u, lo in ((px, ux, cell_lo[0]), (py, uy, cell_lo[1])):
        if abs(u) < 1e-12:
            if not lo <= p <= lo + d:
                return math.inf, -math.inf
            continue
        a, b = (lo - p) / u, (lo + d - p) / u
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
    return t0, t1


def classify_neighbour(
    geom: SensorGeometry,
    pose: tuple[float, float, float],
    cell_lo: Point,
    cell_size: float,
    readings: Sequence[tuple[RangeSensor, float]],
) -> str | None:
    """ "obstacle", "free" or None (the readings do not decide) for the square at cell_lo.

    readings: (sensor, averaged analog signal) pairs, for sensors that point at the cell.
    """
    x, y, th = pose
    votes_free = votes_obstacle = 0
    for sensor, signal in readings:
        a = th + sensor.angle_rad
        ux, uy = math.cos(a), math.sin(a)
        s_in, s_out = _exit_distance(x, y, ux, uy, cell_lo, cell_size)
        if s_out <= s_in:
            continue
        hit = geom.bumper_radius_m + geom.gap(signal)
        reach = geom.bumper_radius_m + geom.range_m
        if hit < math.inf:
            # Anything seen before the far side of the neighbour blocks the way into it: either
            # it is in the neighbour or between us and it (a wall on the cell edge, seen a
            # centimetre early through the pose error).
            if hit <= s_out + 0.01:
                votes_obstacle += 1
            else:
                votes_free += 1
        elif reach >= min(s_out, s_in + 0.5 * cell_size):
            # Nothing seen over (most of) the ray's path through the cell.
            votes_free += 1
    if votes_obstacle:
        return "obstacle"
    if votes_free:
        return "free"
    return None
