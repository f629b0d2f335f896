"""The true tether and the reel that reports it.

The cable is a taut polyline from S over the world's obstacle corners to the robot (core.cable.Cable
over the exact world polygons). Its length is what the reel's payout encoder reads; the bearing is
the direction in which the cable leaves the robot (towards the last anchor) relative to the
robot's heading, CCW positive, in swivel-encoder ticks in [0, ticks_per_rev). The cable cannot pay
out past L: a step that would make it longer is refused (`allows`), and the reel reports OVER
while the robot is held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tc_robot.core.cable import Cable
from tc_robot.core.tether_proto import TetherReading, encode_tether_line
from tc_robot.emulator.noise import NoiseModel

# Below this payout the cable has no direction worth reporting (the robot sits on S).
MIN_BEARING_LENGTH_M = 0.01
# A step that leaves the cable this far below L cannot reach L (length is 1-Lipschitz in the robot's
# position), so the exact length_if query is skipped: it is the costly part of a physics step.
SAFE_MARGIN_M = 0.02
# Motion is applied to the exact cable (and the referee) in chords of this length at most.
SYNC_M = 0.02


@dataclass
class TetherStats:
    lines: int = 0
    held_steps: int = 0
    over_events: int = 0  # rising edges of OVER


class _Crossed:
    """Answers the referee's crossing question with what Cable.move_to already computed."""

    def __init__(self, crossed: bool) -> None:
        self.crossed = crossed

    def crossing(self, a, b) -> bool:
        return self.crossed


class TrueTether:
    """The true cable, synchronised with the robot lazily.

    Updating the exact cable (and the referee) every physics step is the costliest part of a step,
    so motion is aggregated into chords of up to SYNC_M and applied with one move_to; near L every
    step is applied and checked exactly. Between syncs the length is fixed_length + |robot - last
    anchor|, exact unless the cable wrapped within the unsynchronised chord (sub-millimetre).
    """

    def __init__(self, world, start: tuple[float, float], referee=None) -> None:
        self.world = world
        self.limit = float(world.cable_length)
        self.cable = Cable(world.base, world.obstacles, robot=start, boundary=world.boundary)
        self.referee = referee
        self.at = (float(start[0]), float(start[1]))  # where the cable's robot end is
        self.pos = self.at  # where the robot is
        self.over = False  # held at L during the last step
        self.stats = TetherStats()
        self._synced_length = self.cable.length()
        # (p, the cable moved to p, its CableChange) from the last `allows` near L: the next sync,
        # if it is to p, takes it instead of moving the cable again (the same computation).
        self._tried: tuple[tuple[float, float], Cable, object] | None = None

    def length(self) -> float:
        """Current payout (the robot at `pos`)."""
        if self.pos == self.at:
            return self._synced_length
        ax, ay = self.cable.last_anchor()
        return self.cable.fixed_length() + math.hypot(self.pos[0] - ax, self.pos[1] - ay)

    def sync(self, t: float) -> None:
        """Move the exact cable to the robot, telling the referee (before the move) about the chord."""
        if self.pos == self.at:
            return
        tried, self._tried = self._tried, None
        if tried is not None and tried[0] == self.pos:
            self.cable, change = tried[1], tried[2]
        else:
            change = self.cable.move_to(self.pos)
        if self.referee is not None:
            self.referee.on_motion(t, self.at, self.pos, _Crossed(change.crossed))
        self.at = self.pos
        self._synced_length = self.cable.length()
        if self.referee is not None:
            self.referee.on_tether(t, self._synced_length, self.over)

    def allows(self, t: float, p_to) -> bool:
        """Whether the robot may move from `pos` to p_to without paying out past L."""
        # The taut length is 1-Lipschitz in the robot's position: far from L nothing can go wrong.
        bound = self._synced_length + math.hypot(p_to[0] - self.at[0], p_to[1] - self.at[1])
        if bound < self.limit - SAFE_MARGIN_M:
            return True
        self.sync(t)
        # Cable.length_if(p_to), keeping the moved copy for the sync that follows if the move is made.
        p = (float(p_to[0]), float(p_to[1]))
        moved = self.cable.copy()
        self._tried = (p, moved, moved.move_to(p))
        grow = moved.length()
        # At L, a move that does not lengthen the cable (turning back, sliding round) is fine.
        return grow <= self.limit or grow <= self._synced_length

    def moved(self, t: float, p) -> None:
        self.pos = (float(p[0]), float(p[1]))
        if math.hypot(self.pos[0] - self.at[0], self.pos[1] - self.at[1]) >= SYNC_M:
            self.sync(t)

    def set_over(self, t: float, held: bool) -> None:
        if held:
            self.stats.held_steps += 1
            if not self.over:
                self.stats.over_events += 1
        if held != self.over:
            self.over = held
            if self.referee is not None:
                self.referee.on_tether(t, self.length(), held)

    def bearing(self, pose, length: float | None = None) -> float | None:
        """Cable direction at the robot relative to its heading (rad, CCW), None near S.

        `length`: the current length() when the caller has it already."""
        if (self.length() if length is None else length) < MIN_BEARING_LENGTH_M:
            return None
        ax, ay = self.cable.last_anchor()
        x, y, th = pose
        if math.hypot(ax - x, ay - y) < 1e-9:
            return None
        return math.atan2(ay - y, ax - x) - th


class Reel:
    """The reel's serial output: one `$TETH` line every 1/rate_hz seconds."""

    def __init__(self, spec, noise: NoiseModel, *, t0: float = 0.0) -> None:
        self.spec = spec
        self.noise = noise
        self.period = 1.0 / float(spec.rate_hz)
        self.next_t = t0 + self.period
        self.seq = 0
        self.fault = False  # status FAULT forced by fault injection
        self.last: TetherReading | None = None

    def line(self, t: float, length_m: float, bearing: float | None, over: bool) -> bytes:
        spec = self.spec
        payout = max(0, round(self.noise.reel(length_m) * spec.ticks_per_metre))
        ticks = None
        rev = int(spec.bearing_ticks_per_rev)
        if rev and bearing is not None:
            b = self.noise.bearing(bearing)
            ticks = round((b % (2 * math.pi)) / (2 * math.pi) * rev) % rev
        status = "FAULT" if self.fault else ("OVER" if over else "OK")
        reading = TetherReading(self.seq, payout, ticks, status, t)
        self.last = reading
        self.seq = (self.seq + 1) & 0xFFFF
        return encode_tether_line(reading, rev or None)
