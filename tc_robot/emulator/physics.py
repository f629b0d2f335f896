"""Rigid-body physics of the Create: differential drive, collisions, sensors and battery.

Sans-I/O: `propose(dt, targets)` computes where one step would take the robot, the caller may veto
it (the tether holds the robot at L), then `commit()` or `hold()`. Sensors are computed lazily when
the OI machine reads them (`sensor_value`), so a 5 ms step costs little when nothing is asked.

Choices (the spec gives no numbers for these):
- Acceleration 1.0 m/s^2, applied to both wheels with one scale factor so an arc keeps its shape
  while ramping; 500 mm/s is reached in 0.5 s, roughly what a loaded Create 2 does on a hard floor.
- The ~28.5 mm/s speed-controller resolution is not modelled (commanded speeds are reached exactly).
- The robot is a disc of diameter profiles.body_diameter(profile, D) (0.85 D at most) so it fits a free cell.
- Contact: a step that would bring the disc into a wall is cut at the contact point and the wheels
  stall (encoders stop); moves that do not reduce the clearance (sliding, backing off, spinning)
  are always allowed.
- Bumper: contacts within +-15 deg of the heading press both switches, up to +-90 deg the one on
  that side; the rear has no bumper.
- Light bumpers (Create 2) look out at +72, +45, +15, -15, -45, -72 deg (left to right, packets
  46-51); the signal is 4095*exp(-d/40 mm) of the gap d to the nearest wall along the ray (0 beyond
  0.25 m); a bit of packet 45 is set when d < 50 mm. The wall sensor (8, 27) looks right (-90 deg).
- Cliff sensors at +60, +20, -20, -60 deg on the bumper rim; a world's drop polygons are cliffs. A
  robot whose centre is over a drop has fallen: both wheel drops set, no further motion.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

from tc_robot.core.oi import packets as P
from tc_robot.core.profiles import body_diameter
from tc_robot.emulator.noise import NoiseModel

ACCEL_MM_S2 = 1000.0
CONTACT_MARGIN_M = 0.001
LIGHT_ANGLES = tuple(math.radians(a) for a in (72, 45, 15, -15, -45, -72))
LIGHT_RANGE_M = 0.25
LIGHT_SCALE_M = 0.040
LIGHT_BIT_M = 0.050
WALL_ANGLE = math.radians(-90)
RAY_ANGLES = (*LIGHT_ANGLES, WALL_ANGLE)  # the order of gaps()
CLIFF_ANGLES = tuple(math.radians(a) for a in (60, 20, -20, -60))
BUMP_BOTH_RAD = math.radians(15)
BUCKET_M = 0.5
NEAR_SLACK_M = 0.02  # the walls near the robot are looked up again after it moved this far
STALL_OVERCURRENT_S = 0.5


def _wrap(a: float) -> float:
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


class SegmentIndex:
    """Wall segments bucketed on a coarse grid, for nearest-wall and ray queries near the robot."""

    def __init__(self, polygons) -> None:
        self.segments: list[tuple[float, float, float, float]] = []
        for poly in polygons:
            n = len(poly)
            for i in range(n):
                (ax, ay), (bx, by) = poly[i], poly[(i + 1) % n]
                self.segments.append((float(ax), float(ay), float(bx), float(by)))
        self._buckets: dict[tuple[int, int], list[int]] = {}
        for k, (ax, ay, bx, by) in enumerate(self.segments):
            for i in range(math.floor(min(ax, bx) / BUCKET_M), math.floor(max(ax, bx) / BUCKET_M) + 1):
                for j in range(math.floor(min(ay, by) / BUCKET_M), math.floor(max(ay, by) / BUCKET_M) + 1):
                    self._buckets.setdefault((i, j), []).append(k)
        # The answer depends only on the range of buckets the query square touches: memoised, with
        # each segment's direction and bounding box for the ray casts (see RayFan).
        self._near: dict[tuple[int, int, int, int], tuple[tuple, tuple]] = {}

    def near(self, x: float, y: float, rad: float) -> tuple[tuple[float, float, float, float], ...]:
        """Every segment in a bucket the square of half-side rad around (x, y) touches (a
        superset of those within rad). The same tuple is returned for the same buckets."""
        return self.near_entry(x, y, rad)[0]

    def near_entry(self, x: float, y: float, rad: float) -> tuple[tuple, tuple]:
        """(segments as in `near`, the same segments prepared for RayFan.cast)."""
        key = (
            math.floor((x - rad) / BUCKET_M),
            math.floor((x + rad) / BUCKET_M),
            math.floor((y - rad) / BUCKET_M),
            math.floor((y + rad) / BUCKET_M),
        )
        entry = self._near.get(key)
        if entry is None:
            found: set[int] = set()
            b = self._buckets
            for i in range(key[0], key[1] + 1):
                for j in range(key[2], key[3] + 1):
                    ks = b.get((i, j))
                    if ks:
                        found.update(ks)
            segs = tuple(self.segments[k] for k in found)
            rays = tuple(
                (ax, ay, bx - ax, by - ay, min(ax, bx), max(ax, bx), min(ay, by), max(ay, by))
                for ax, ay, bx, by in segs
            )
            entry = self._near[key] = (segs, rays)
        return entry


def nearest_on_segments(x: float, y: float, segs) -> tuple[float, float, float]:
    """(distance, px, py): the nearest point of the segments to (x, y); inf when there are none."""
    best = (math.inf, x, y)
    for ax, ay, bx, by in segs:
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        u = 0.0 if ll == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / ll))
        px, py = ax + u * dx, ay + u * dy
        d = math.hypot(x - px, y - py)
        if d < best[0]:
            best = (d, px, py)
    return best


def ray_hit(x: float, y: float, angle: float, segs, max_range: float) -> float:
    """Distance along the ray to the first segment, or inf beyond max_range."""
    cx, cy = math.cos(angle), math.sin(angle)
    best = math.inf
    for ax, ay, bx, by in segs:
        ex, ey = bx - ax, by - ay
        den = cx * ey - cy * ex
        if den == 0:
            continue
        wx, wy = ax - x, ay - y
        s = (wx * ey - wy * ex) / den  # along the ray
        u = (wx * cy - wy * cx) / den  # along the segment
        if 0 <= s < best and 0.0 <= u <= 1.0:
            best = s
    return best if best <= max_range else math.inf


class RayFan:
    """Rays from one point at fixed angles relative to a heading, cast together (`cast`).

    Each result is exactly what ray_hit gives for that ray (the same arithmetic on the same
    segments), but a ray is tested only against the segments it can hit: those whose angular span
    seen from the point, widened by ARC_EPS, contains the ray. A ray outside a span by more than
    that misses the segment by far more than rounding could ever bridge, so nothing is lost.
    """

    ARC_EPS = 1e-6  # rad

    def __init__(self, rel_angles) -> None:
        self.rel = tuple(float(a) for a in rel_angles)
        if not all(-math.pi < a < math.pi for a in self.rel):
            raise ValueError("rel_angles: each must be in (-pi, pi)")
        order = sorted(range(len(self.rel)), key=self.rel.__getitem__)
        self.sorted = [self.rel[i] for i in order]  # the rays by angle; `cast` works in this order
        self.slot = [order.index(i) for i in range(len(self.rel))]  # ray i is sorted[slot[i]]

    def cast(
        self, x: float, y: float, theta: float, prepared, max_range: float, offset: float = 0.0
    ) -> list[float]:
        """Distance along each ray (theta + rel angle, in the order given) to the first segment,
        less `offset`; inf beyond max_range. `prepared` as from SegmentIndex.near_entry."""
        inf, pi, tau, eps = math.inf, math.pi, 2 * math.pi, self.ARC_EPS
        ang = self.sorted
        n = len(ang)
        best = [inf] * n
        trig: list = [None] * n  # (cos, sin) of each ray, when first needed
        atan2, cos, sin = math.atan2, math.cos, math.sin
        left, right = bisect.bisect_left, bisect.bisect_right
        lim = max_range + 1e-9
        hit = False
        for ax, ay, ex, ey, x0, x1, y0, y1 in prepared:
            # A segment whose bounding box is beyond max_range cannot give a hit within range.
            if not (x0 - lim <= x <= x1 + lim and y0 - lim <= y <= y1 + lim):
                continue
            hit = True
            wx, wy = ax - x, ay - y  # a - p
            bx, by = wx + ex, wy + ey  # b - p
            if wx * wx + wy * wy < 1e-24 or bx * bx + by * by < 1e-24:
                js = range(n)  # the point is on an end: every ray starts on the segment
            else:
                lo = (atan2(wy, wx) - theta + pi) % tau - pi
                d = (atan2(by, bx) - theta - lo + pi) % tau - pi  # signed span from a to b
                if d < 0:
                    lo, d = lo + d, -d
                if d >= pi - eps:
                    js = range(n)  # the point is on the segment (or as good as)
                else:
                    lo -= eps
                    hi = lo + d + 2 * eps
                    js = range(left(ang, lo), right(ang, hi))
                    if hi > pi:  # the span wraps round (at most one end can: d < pi)
                        js = itertools.chain(js, range(right(ang, hi - tau)))
                    elif lo < -pi:
                        js = itertools.chain(js, range(left(ang, lo + tau), n))
            num = wx * ey - wy * ex  # what does not depend on the ray
            for j in js:
                c = trig[j]
                if c is None:
                    t = theta + ang[j]
                    c = trig[j] = (cos(t), sin(t))
                cx, cy = c
                # As in ray_hit:
                den = cx * ey - cy * ex
                if den == 0:
                    continue
                s = num / den  # along the ray
                if 0 <= s < best[j]:
                    u = (wx * cy - wy * cx) / den  # along the segment
                    if 0.0 <= u <= 1.0:
                        best[j] = s
        if not hit:
            return [inf] * n
        return [best[j] - offset if best[j] <= max_range else inf for j in self.slot]


RAY_FAN = RayFan(RAY_ANGLES)


def point_in_polygon(x: float, y: float, poly) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


@dataclass(slots=True)
class Proposal:
    """One physics step as it would happen if nothing holds the robot back."""

    x: float
    y: float
    theta: float
    right_mm: float  # wheel surface travel (what the encoders count)
    left_mm: float
    contact: bool  # the step was cut short at a wall


class Physics:
    """The true robot: pose, wheel speeds, contacts, battery; sensor values on demand."""

    def __init__(self, world, profile, noise: NoiseModel, pose: tuple[float, float, float]) -> None:
        self.world = world
        self.profile = profile
        self.noise = noise
        self.x, self.y, self.theta = (float(v) for v in pose)
        self.radius = body_diameter(profile, world.cell_size) / 2.0
        self.base_m = profile.wheel_base_m
        self.true_base_m = profile.wheel_base_m * noise.base_scale
        self.vr = 0.0  # actual wheel surface speeds, mm/s
        self.vl = 0.0
        self.index = SegmentIndex(world.walls())
        self.drops = tuple(world.drops)
        self.search_m = self.radius + LIGHT_RANGE_M + 0.05
        self._lb = -math.inf  # lower bound on clearance at (_lbx, _lby)
        self._lbx = self._lby = 0.0
        self.contact = False
        self.contact_angle = 0.0  # direction of the contact relative to the heading
        self.stalled = False
        self.stall_time = 0.0
        self.fallen = False
        self.forward_progress = False
        self.injected_drops = 0  # wheel-drop bits forced by fault injection
        self.injected_cliff = False
        self.charger = False
        self.capacity_mah = 2696.0
        self.charge_mah = 2500.0
        self.current_ma = -180.0
        self.steps = 0
        # The walls near the robot (see _near_prepared) and where they were looked up.
        self._near_x = self._near_y = math.inf
        self._near_entry: tuple[tuple, tuple] = ((), ())
        # Per-step caches of the sensor geometry (valid while `steps` equals the stamp).
        self._cliff_step = -1
        self._cliff: tuple[bool, bool, bool, bool] = (False, False, False, False)
        self._gaps_step = -1
        self._gaps: tuple[float, ...] = (math.inf,) * 7
        self._lights_step = -1
        self._light: tuple[int, tuple[float, ...]] = (0, (0.0,) * 6)
        self._getters = self._make_getters()
        self._blocks = self._make_blocks()
        self._update_contact()

    # ---- motion --------------------------------------------------------------------------------
    def ramp(self, dt: float, target_r: float, target_l: float) -> None:
        """Move the actual wheel speeds toward the targets under the acceleration limit."""
        dr, dl = target_r - self.vr, target_l - self.vl
        big = max(abs(dr), abs(dl))
        if big == 0:
            return
        k = min(1.0, ACCEL_MM_S2 * dt / big)
        self.vr += k * dr
        self.vl += k * dl

    def brake(self) -> None:
        """Safe mode's reflex stop: the motors are switched off at once."""
        self.vr = self.vl = 0.0

    @property
    def moving(self) -> bool:
        return self.vr != 0.0 or self.vl != 0.0

    def propose(self, dt: float) -> Proposal:
        """The step the current wheel speeds make, cut at a wall contact (no interpenetration)."""
        if self.fallen:
            return Proposal(self.x, self.y, self.theta, 0.0, 0.0, False)
        rmm, lmm = self.vr * dt, self.vl * dt
        gr, gl = self.noise.ground_travel(rmm / 1000.0, lmm / 1000.0)
        ds = (gr + gl) / 2.0
        dth = (gr - gl) / self.true_base_m
        mid = self.theta + dth / 2.0
        nx, ny = self.x + ds * math.cos(mid), self.y + ds * math.sin(mid)
        need = self.radius
        if self._lb - math.hypot(nx - self._lbx, ny - self._lby) >= need:  # far from every wall
            a = math.fmod(self.theta + dth + math.pi, 2 * math.pi)  # _wrap, inlined
            if a <= 0:
                a += 2 * math.pi
            return Proposal(nx, ny, a - math.pi, rmm, lmm, False)
        segs = self._near()  # within r + 0.3 m of here: covers any one step
        here = min(nearest_on_segments(self.x, self.y, segs)[0], self.search_m)

        def free(x: float, y: float) -> bool:
            # Touching no wall, or no closer to one than now (sliding along it or backing off).
            there = nearest_on_segments(x, y, segs)[0]
            return there >= need or there >= here - 1e-12

        if free(nx, ny):
            return Proposal(nx, ny, _wrap(self.theta + dth), rmm, lmm, False)
        # Bisect for the contact point along the step's translation. The turn is kept: the body
        # is a disc, so turning never brings it closer to a wall, and a robot pressed against one
        # still pivots on its wheels (its bumper scrapes along). Cutting the turn too wedged the
        # robot for good beside a single wall whenever the slip noise put a hair of forward
        # motion into a turn on the spot. The encoders count the turn and the travel made.
        cm, sm = math.cos(mid), math.sin(mid)
        lo, hi = 0.0, 1.0
        for _ in range(10):
            f = (lo + hi) / 2.0
            if free(self.x + f * ds * cm, self.y + f * ds * sm):
                lo = f
            else:
                hi = f
        travel, turn = (rmm + lmm) / 2.0, (rmm - lmm) / 2.0
        return Proposal(
            self.x + lo * ds * cm,
            self.y + lo * ds * sm,
            _wrap(self.theta + dth),
            lo * travel + turn,
            lo * travel - turn,
            True,
        )

    def commit(self, p: Proposal, dt: float) -> None:
        dist = math.hypot(p.x - self.x, p.y - self.y)
        fwd = (p.x - self.x) * math.cos(self.theta) + (p.y - self.y) * math.sin(self.theta)
        self.forward_progress = fwd > 0.002 * dt  # > 2 mm/s ahead
        self.x, self.y, self.theta = p.x, p.y, p.theta
        if p.contact:
            self._stall(dt)
        else:
            self.stalled = False
            self.stall_time = 0.0
        self.steps += 1
        if dist > 0 or p.contact:
            self._update_contact()
        if self.drops and any(point_in_polygon(self.x, self.y, d) for d in self.drops):
            self.fallen = True
            self.brake()
        self._battery(dt)

    def hold(self, dt: float) -> None:
        """The step was vetoed (tether at L): the robot stays, its wheels stall."""
        self.forward_progress = False
        self._stall(dt)
        self.steps += 1
        self._battery(dt)

    def _stall(self, dt: float) -> None:
        self.stalled = True
        self.stall_time += dt
        # The wall stops the travel, not the turn (see propose): the wheels keep their difference.
        turn = (self.vr - self.vl) / 2.0
        self.vr, self.vl = turn, -turn

    def _clear_beyond(self, d: float) -> bool:
        """True when the lower bound proves no wall within d of the centre (no query needed)."""
        return self._lb - math.hypot(self.x - self._lbx, self.y - self._lby) > d + 1e-9

    def _near(self):
        """Walls that may be within search_m of the robot (see _near_prepared)."""
        return self._near_prepared()[0]

    def _near_prepared(self) -> tuple[tuple, tuple]:
        """(segments, the same prepared for RayFan.cast) that may be within search_m of the robot.

        Recomputed only when the robot has moved more than NEAR_SLACK_M (along x or y) from where
        it was last computed, so it is taken with that much more margin: the bucket query's walls
        less those whose bounding box is farther than search_m + NEAR_SLACK_M. Every answer the
        callers derive is the same as from the bucket query here and now: a wall beyond search_m
        is farther than any clearance or ray range they look at (a step moves the robot far less
        than search_m - radius), and the order of the walls is kept.
        """
        x, y = self.x, self.y
        if abs(x - self._near_x) > NEAR_SLACK_M or abs(y - self._near_y) > NEAR_SLACK_M:
            rad = self.search_m + NEAR_SLACK_M
            segs, rays = self.index.near_entry(x, y, rad)
            lim = rad + 1e-9
            keep = [
                k
                for k, (_, _, _, _, x0, x1, y0, y1) in enumerate(rays)
                if x0 - lim <= x <= x1 + lim and y0 - lim <= y <= y1 + lim
            ]
            if len(keep) < len(segs):
                segs, rays = tuple(segs[k] for k in keep), tuple(rays[k] for k in keep)
            self._near_entry = (segs, rays)
            self._near_x, self._near_y = x, y
        return self._near_entry

    def _update_contact(self) -> None:
        if self._clear_beyond(self.radius + CONTACT_MARGIN_M):
            self.contact = False
            return
        segs = self._near()
        d, px, py = nearest_on_segments(self.x, self.y, segs)
        self._lb, self._lbx, self._lby = min(d, self.search_m), self.x, self.y
        self.contact = d <= self.radius + CONTACT_MARGIN_M
        if self.contact:
            self.contact_angle = _wrap(math.atan2(py - self.y, px - self.x) - self.theta)

    def _battery(self, dt: float) -> None:
        # Idle electronics ~180 mA plus ~0.6 mA per mm/s of wheel speed; a stalled motor draws ~1 A.
        motor = 0.6 * (abs(self.vr) + abs(self.vl)) + (1000.0 if self.stalled else 0.0)
        self.current_ma = -(180.0 + motor)
        self.charge_mah = max(0.0, self.charge_mah + self.current_ma * dt / 3600.0)

    # ---- sensors -------------------------------------------------------------------------------
    @property
    def bumps(self) -> tuple[bool, bool]:
        """(left, right) bumper switches."""
        if not self.contact:
            return False, False
        a = self.contact_angle
        if abs(a) <= BUMP_BOTH_RAD:
            return True, True
        if abs(a) > math.pi / 2:
            return False, False
        return a > 0, a < 0

    def cliffs(self) -> tuple[bool, bool, bool, bool]:
        """(left, front left, front right, right) over a drop."""
        if self._cliff_step == self.steps:
            return self._cliff
        if self.drops:
            r = self.radius * 0.95
            c = tuple(
                any(
                    point_in_polygon(
                        self.x + r * math.cos(self.theta + a), self.y + r * math.sin(self.theta + a), d
                    )
                    for d in self.drops
                )
                for a in CLIFF_ANGLES
            )
        else:
            c = (False, False, False, False)
        if self.injected_cliff:
            c = (True, True, True, True)
        self._cliff, self._cliff_step = c, self.steps  # type: ignore[assignment]
        return self._cliff

    def any_cliff(self) -> bool:
        return self.injected_cliff or (bool(self.drops) and any(self.cliffs()))

    def wheel_drops(self) -> int:
        bits = self.injected_drops
        if self.fallen:
            bits |= P.DROP_LEFT | P.DROP_RIGHT
        return bits

    def gaps(self) -> tuple[float, ...]:
        """Gap (m) from the bumper to the nearest wall along the 6 light rays and the wall ray."""
        if self._gaps_step == self.steps:
            return self._gaps
        r = self.radius
        if self._clear_beyond(r + LIGHT_RANGE_M):
            g = (math.inf,) * 7
        else:
            g = tuple(
                RAY_FAN.cast(self.x, self.y, self.theta, self._near_prepared()[1], r + LIGHT_RANGE_M, r)
            )
        self._gaps, self._gaps_step = g, self.steps
        return g

    def lights(self) -> tuple[float, ...]:
        """The 6 light bumper signals before noise (0-4095 scale), from `gaps`."""
        return self._light_info()[1]

    def light_bits(self) -> int:
        """Packet 45: a bit for each light ray whose gap is below LIGHT_BIT_M."""
        return self._light_info()[0]

    def _light_info(self) -> tuple[int, tuple[float, ...]]:
        if self._lights_step != self.steps:
            exp, inf = math.exp, math.inf
            if min(self.gaps()[:6]) == inf:  # no light ray sees a wall
                self._light, self._lights_step = (0, (0.0,) * 6), self.steps
                return self._light
            bits, sig = 0, []
            for bit, g in zip(P.LIGHT_BUMP_BITS, self.gaps(), strict=False):  # the first 6 gaps
                if g < inf:  # a gap is finite or inf
                    if g < LIGHT_BIT_M:
                        bits |= bit
                    sig.append(4095.0 * exp(-max(0.0, g) / LIGHT_SCALE_M))  # _light_signal, inlined
                else:
                    sig.append(0.0)
            self._light, self._lights_step = (bits, tuple(sig)), self.steps
        return self._light

    def _light_signal(self, gap: float) -> float:
        if not math.isfinite(gap):
            return 0.0
        return 4095.0 * math.exp(-max(0.0, gap) / LIGHT_SCALE_M)

    def sensor_value(self, pid: int) -> int:
        """Raw value of a leaf packet the firmware reads from the hardware."""
        return self.sensor_getter(pid)()

    def sensor_getter(self, pid: int):
        """A no-argument function returning the raw value of leaf packet `pid` (0 if not modelled)."""
        fn = self._getters.get(pid)
        return fn if fn is not None else _zero

    def _make_getters(self) -> dict:
        # One closure per leaf packet; the OI machine calls them once per frame, so they read the
        # per-step caches (gaps, lights, cliffs) rather than recompute.
        noise = self.noise
        analog = noise.analog
        light = self._light_signal
        gaps = self.gaps
        lights = self.lights
        cliffs = self.cliffs
        wall_hi = 1023 if self.profile.has_light_bumper else 4095
        drops_fallen = P.DROP_LEFT | P.DROP_RIGHT

        def bumps_drops() -> int:
            bits = self.injected_drops
            if self.fallen:
                bits |= drops_fallen
            if self.contact:
                left, right = self.bumps
                if right:
                    bits |= P.BUMP_RIGHT
                if left:
                    bits |= P.BUMP_LEFT
            return bits

        def overcurrent() -> int:
            if self.stalled and self.stall_time >= STALL_OVERCURRENT_S:
                return P.OVERCURRENT_LEFT_WHEEL | P.OVERCURRENT_RIGHT_WHEEL
            return 0

        def light_signal(k: int):
            def get() -> int:
                v = lights()[k]
                return analog(v) if v > 0 else 0  # no signal, no noise (as analog does)

            return get

        g = {
            7: bumps_drops,
            8: lambda: int(gaps()[6] < LIGHT_BIT_M),
            14: overcurrent,
            21: lambda: P.CHARGING_TRICKLE if self.charger else P.CHARGING_NOT,
            22: lambda: int(14000 + 2400 * self.charge_mah / self.capacity_mah + 0.5 * self.current_ma),
            23: lambda: int(self.current_ma),
            24: lambda: 25,
            25: lambda: int(self.charge_mah),
            26: lambda: int(self.capacity_mah),
            27: lambda: analog(light(gaps()[6]) * wall_hi / 4095, wall_hi),
            34: lambda: P.CHARGER_INTERNAL if self.charger else 0,
            45: self.light_bits,
            54: lambda: int(1000 if self.stalled else 60 + 0.4 * abs(self.vl)),
            55: lambda: int(1000 if self.stalled else 60 + 0.4 * abs(self.vr)),
            58: lambda: P.STASIS_TOGGLING if self.forward_progress else 0,
        }
        for k in range(4):
            g[9 + k] = lambda k=k: int(cliffs()[k])
            g[28 + k] = lambda k=k: analog(40.0 if cliffs()[k] else 2600.0)
        for k in range(6):
            g[46 + k] = light_signal(k)
        # Dirt, unused, IR (the OI applies the profile's "none" value), buttons, brushes: 0.
        return g

    def _make_blocks(self) -> dict:
        # Runs of packets a frame usually carries together, read in one call (the same values, in
        # the same order, as the getters of _make_getters one by one).
        noise, cliffs, lights = self.noise, self.cliffs, self.lights
        return {
            (9, 10, 11, 12): lambda: [int(c) for c in cliffs()],
            (28, 29, 30, 31): lambda: [noise.analog(40.0 if c else 2600.0) for c in cliffs()],
            (46, 47, 48, 49, 50, 51): lambda: noise.analog_many(lights()),
        }

    def sensor_blocks(self) -> dict[tuple[int, ...], Callable[[], list[int]]]:
        """{run of leaf packet ids: a function returning their raw values as a list}: what
        `sensor_getter` gives for each id of the run, read in order, in one call."""
        return dict(self._blocks)


def _zero() -> int:
    return 0
