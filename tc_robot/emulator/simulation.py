"""Simulation: world + robot (OI machine and physics) + true tether + reel + referee, on given times.

Sans-I/O. The host's bytes go in with `receive_oi(data, t)`; `advance(t)` steps the physics on a
fixed 5 ms grid up to t and returns the robot's and the reel's output produced in (t_prev, t].
`next_event_time()` says when the next output is due, so a virtual-clock loop can jump there.

Fault injection (FaultPlan, or the runtime methods) acts where the real failures act: flipped and
dropped bytes on the robot's serial output, a stalled stream, an unplugged cable (no bytes either
way; the pty server also removes the device), wheel drops, cliffs, a charger, a reel fault.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from tc_robot.emulator.noise import NoiseModel
from tc_robot.emulator.oi_machine import CreateOI, Mode, Quirks
from tc_robot.emulator.physics import Physics
from tc_robot.emulator.referee import Referee
from tc_robot.emulator.tether import Reel, TrueTether

_SAFE = Mode.SAFE
STEP_S = 0.015  # the robot refreshes its sensors every 15 ms; each stream frame sees one new step

WINDOW_KINDS = ("stall", "unplug", "wheel-drop", "cliff", "charger", "reel-fault")
FAULT_KINDS = ("flip", "drop", *WINDOW_KINDS)


@dataclass
class FaultPlan:
    """Faults to inject. Times are simulation seconds; a window without a duration never ends.

    Text form (`--fault`): `flip:rate=1e-4`, `flip:at=3.5`, `drop:rate=0.001`, `drop:at=2,count=5`,
    `stall:at=5,for=0.5`, `unplug:at=10,for=2`, `wheel-drop:at=3,for=1`, `cliff:at=4,for=0.2`,
    `charger:at=6`, `reel-fault:at=7,for=1`.
    """

    flip_rate: float = 0.0  # per robot output byte: one random bit flipped
    drop_rate: float = 0.0  # per robot output byte: lost
    flip_at: list[tuple[float, int]] = field(default_factory=list)  # (t, count of bytes)
    drop_at: list[tuple[float, int]] = field(default_factory=list)
    windows: list[tuple[str, float, float]] = field(default_factory=list)  # (kind, start, end)

    @classmethod
    def parse(cls, specs: Iterable[str]) -> FaultPlan:
        plan = cls()
        for spec in specs:
            plan.add_spec(spec)
        return plan

    def add_spec(self, spec: str) -> None:
        kind, _, rest = spec.partition(":")
        kind = kind.strip().replace("_", "-")
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault: {spec!r}: unknown kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
        kv: dict[str, float] = {}
        for item in filter(None, (s.strip() for s in rest.split(","))):
            key, eq, value = item.partition("=")
            try:
                kv[key.strip()] = float(value)
            except ValueError:
                raise ValueError(f"fault: {spec!r}: {item!r} is not key=number") from None
            if not eq:
                raise ValueError(f"fault: {spec!r}: {item!r} is not key=number")
        allowed = {"flip": {"rate", "at", "count"}, "drop": {"rate", "at", "count"}}.get(kind, {"at", "for"})
        unknown = set(kv) - allowed
        if unknown:
            raise ValueError(f"fault: {spec!r}: unknown keys {sorted(unknown)} (allowed {sorted(allowed)})")
        if kind in ("flip", "drop"):
            if "rate" in kv:
                if not 0.0 <= kv["rate"] <= 1.0:
                    raise ValueError(f"fault: {spec!r}: rate must be in 0..1")
                setattr(self, f"{kind}_rate", kv["rate"])
            if "at" in kv:
                getattr(self, f"{kind}_at").append((kv["at"], int(kv.get("count", 1))))
            if not kv:
                raise ValueError(f"fault: {spec!r}: needs rate= or at=")
        else:
            if "at" not in kv:
                raise ValueError(f"fault: {spec!r}: needs at=")
            self.windows.append((kind, kv["at"], kv["at"] + kv.get("for", math.inf)))

    def active(self, kind: str, t: float) -> bool:
        return any(k == kind and a <= t < b for k, a, b in self.windows)

    @property
    def scheduled(self) -> bool:
        """Any fault at a set time (a window, a flip or a drop at t): edges() is not empty."""
        return bool(self.windows or self.flip_at or self.drop_at)

    @property
    def has_faults(self) -> bool:
        """Any fault at all, scheduled or at a random rate."""
        return self.scheduled or self.flip_rate > 0 or self.drop_rate > 0

    def edges(self) -> list[float]:
        """Every time at which some fault starts or ends (for next_event_time)."""
        out = [a for _, a, _ in self.windows] + [b for _, _, b in self.windows if math.isfinite(b)]
        return out + [t for t, _ in self.flip_at] + [t for t, _ in self.drop_at]


@dataclass
class FaultStats:
    flipped: int = 0
    dropped: int = 0
    stalled: int = 0  # output bytes lost to a stalled stream
    unplugged_out: int = 0
    unplugged_in: int = 0


class Simulation:
    def __init__(
        self,
        world,
        profile,
        *,
        seed: int = 0,
        noise: str = "realistic",
        quirks: dict | None = None,
        faults: FaultPlan | None = None,
        start_pose: tuple[float, float, float] | None = None,
        step_s: float = STEP_S,
    ) -> None:
        self.world = world
        self.profile = profile
        self.seed = seed
        self.noise = NoiseModel.make(noise, seed)
        self._fault_rng = np.random.default_rng([seed, 0xFA17])  # own stream: faults do not shift noise
        pose = tuple(start_pose) if start_pose is not None else (world.base[0], world.base[1], 0.0)
        self.physics = Physics(world, profile, self.noise, pose)
        self.oi = CreateOI(profile, self.physics, quirks=Quirks.resolve(profile, quirks))
        self.referee = Referee(world, robot_diameter=2 * self.physics.radius)
        self.true_tether = TrueTether(world, pose[:2], self.referee)
        self.reel = Reel(profile.tether, self.noise)
        self.faults = faults or FaultPlan()
        self.fault_stats = FaultStats()
        self.step_s = step_s
        self.now = 0.0
        self._tp = 0.0  # physics time (a multiple of step_s)
        self._steps = 0
        self._oi_out = bytearray()
        self._tether_out = bytearray()
        self._blocked = False
        self.referee.on_true_pose(0.0, pose[0], pose[1], pose[2])
        self.referee.on_tether(0.0, self.true_tether.length(), False)

    # ---- the contract --------------------------------------------------------------------------
    @property
    def tether(self):
        """The true Cable (brought up to the robot's position first)."""
        self.true_tether.sync(self.now)
        return self.true_tether.cable

    def truth_cable(self) -> tuple[list[list[float]], float]:
        """The true cable's points and length as they stand, for recording the truth.

        Unlike `tether` this does not sync the cable: syncing on read would change the chord
        batching, and so the emulator's output, depending on whether anyone records.
        """
        tt = self.true_tether
        return [list(p) for p in tt.cable.anchors] + [list(tt.pos)], tt.length()

    @property
    def truth(self) -> tuple[float, float, float]:
        p = self.physics
        return (p.x, p.y, p.theta)

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(right, left) actual wheel speeds, mm/s."""
        return (self.physics.vr, self.physics.vl)

    @property
    def stopped_wheels(self) -> bool:
        """The firmware drives no wheel: zero targets (or a mode without motion) and no motion left."""
        tr, tl = self.oi.wheel_targets
        return tr == 0 and tl == 0 and not self.physics.moving

    def receive_oi(self, data: bytes, t: float) -> None:
        """Bytes the host wrote to the robot's port at time t (any chunking)."""
        if t > self.now:
            self._run_to(t)
        if self.faults.active("unplug", t):
            self.fault_stats.unplugged_in += len(data)
            return
        self.oi.receive(bytes(data), max(t, self.now))

    def advance(self, t: float) -> tuple[bytes, bytes]:
        """Step to t; (robot -> host OI bytes, reel -> host bytes) produced since the last call."""
        if t > self.now:
            if self._tp + self.step_s <= t + 1e-12:
                self._run_to(t)
            else:
                self.now = t  # no physics step before t (what _run_to would do)
        self._emit(self.now)
        oi = teth = b""
        if self._oi_out:
            oi = bytes(self._oi_out)
            self._oi_out.clear()
        if self._tether_out:
            teth = bytes(self._tether_out)
            self._tether_out.clear()
        return oi, teth

    def next_event_time(self) -> float:
        """When the next output is due (a stream frame, a reel line, a banner line, a fault edge)."""
        now = self.now
        if self._oi_out or self._tether_out:
            return now
        t = self.oi.next_output_time(now)
        if self.reel.next_t < t:
            t = self.reel.next_t
        plan = self.faults
        if plan.scheduled:
            for e in plan.edges():
                if e > now:
                    t = min(t, e)
        return t if t > now else now

    def report(self) -> dict:
        self.true_tether.sync(self.now)
        return self.referee.report(self.now, self.truth, self.true_tether.length())

    def stats(self) -> dict:
        """Emulator counters for the final JSON (next to the referee's report)."""
        oi = self.oi
        return {
            "frames_sent": oi.stats.frames,
            "commands_received": oi.stats.commands,
            "ignored_commands": oi.stats.ignored,
            "unknown_bytes": oi.stats.unknown,
            "lost_input_bytes": oi.stats.lost_in,
            "sensor_replies": oi.stats.sensor_replies,
            "safety_stops": oi.stats.safety_stops,
            "overrun_frames": oi.stats.overrun_frames,
            "oi_bytes_out": oi.stats.bytes_out,
            "reel_lines": self.reel.seq if self.reel.last else 0,
            "held_at_L_steps": self.true_tether.stats.held_steps,
            "baud": oi.baud,
            "asleep": oi.asleep,
            "faults": dict(self.fault_stats.__dict__),
        }

    # ---- runtime fault injection ---------------------------------------------------------------
    def inject(self, spec: str) -> None:
        """Add a fault in the text form of FaultPlan (e.g. "stall:at=12,for=0.5")."""
        self.faults.add_spec(spec)

    def unplug(self, t: float, down_for: float) -> None:
        self.faults.windows.append(("unplug", t, t + down_for))

    def stall(self, t: float, duration: float) -> None:
        self.faults.windows.append(("stall", t, t + duration))

    def flip_bytes(self, t: float, count: int = 1) -> None:
        self.faults.flip_at.append((t, count))

    def drop_bytes(self, t: float, count: int = 1) -> None:
        self.faults.drop_at.append((t, count))

    def wake(self, t: float) -> None:
        """A BRC pulse on the robot's port."""
        self.oi.wake(t)

    # ---- internals -----------------------------------------------------------------------------
    def _run_to(self, t: float) -> None:
        dt = self.step_s
        while self._tp + dt <= t + 1e-12:
            self._steps += 1
            self._tp = self._steps * dt
            self._step(self._tp, dt)
            self.now = self._tp
            self._emit(self._tp)
        self.now = t

    def _step(self, t: float, dt: float) -> None:
        ph, oi, teth, plan = self.physics, self.oi, self.true_tether, self.faults
        if plan.windows:
            ph.injected_drops = 12 if plan.active("wheel-drop", t) else 0  # both wheel-drop bits
            ph.injected_cliff = plan.active("cliff", t)
            ph.charger = plan.active("charger", t)
            self.reel.fault = plan.active("reel-fault", t)
        tr, tl = oi.wheel_targets
        ph.ramp(dt, tr, tl)
        held = False
        blocked = False
        if ph.moving:
            prop = ph.propose(dt)
            p_to = (prop.x, prop.y)
            if p_to != (ph.x, ph.y) and not teth.allows(t, p_to):
                held = True
                ph.hold(dt)
            else:
                ph.commit(prop, dt)
                teth.moved(t, p_to)
                oi.on_wheel_travel(prop.right_mm, prop.left_mm)
                blocked = prop.contact
        else:
            ph.forward_progress = False
            ph._battery(dt)
        if held or teth.over:  # else set_over has nothing to do
            teth.set_over(t, held)
        if blocked and not self._blocked:
            teth.sync(t)
            self.referee.on_collision(t)
        self._blocked = blocked
        # Safe mode's reflexes, when there is anything to react to (any_cliff reads cliffs() only
        # when the world has drops, so skipping it otherwise changes nothing).
        if oi.mode == _SAFE and (
            ph.injected_drops or ph.fallen or ph.charger or ph.injected_cliff or ph.drops
        ):
            drop = bool(ph.wheel_drops())
            cliff = ph.any_cliff()
            # safety_event acts only on one of these (the common case is none: skip the call).
            if (drop or cliff or ph.charger) and oi.safety_event(
                t, wheel_drop=drop, cliff=cliff, charger=ph.charger
            ):
                ph.brake()

    def _emit(self, t: float) -> None:
        out = self.oi.poll(t)
        if out:
            self._oi_out += self._fault_filter(out, t)
        reel = self.reel
        if reel.next_t <= t + 1e-12:
            teth, ph = self.true_tether, self.physics
            while reel.next_t <= t + 1e-12:
                length = teth.length()
                bearing = teth.bearing((ph.x, ph.y, ph.theta), length)
                self._tether_out += reel.line(reel.next_t, length, bearing, teth.over)
                reel.next_t += reel.period

    def _fault_filter(self, data: bytes, t: float) -> bytes:
        plan, st = self.faults, self.fault_stats
        if not plan.has_faults:
            return data
        if plan.windows:
            if plan.active("unplug", t):
                st.unplugged_out += len(data)
                return b""
            if plan.active("stall", t):
                st.stalled += len(data)
                return b""
        buf = bytearray(data)
        if plan.flip_at or plan.drop_at:
            buf = self._scheduled(buf, t)
        if plan.flip_rate > 0:
            rng = self._fault_rng
            for i in np.nonzero(rng.random(len(buf)) < plan.flip_rate)[0]:
                buf[i] ^= 1 << int(rng.integers(8))
                st.flipped += 1
        if plan.drop_rate > 0:
            keep = self._fault_rng.random(len(buf)) >= plan.drop_rate
            st.dropped += int(len(buf) - keep.sum())
            buf = bytearray(b for b, k in zip(buf, keep, strict=True) if k)
        return bytes(buf)

    def _scheduled(self, buf: bytearray, t: float) -> bytearray:
        plan, st, rng = self.faults, self.fault_stats, self._fault_rng
        for lst, kind in ((plan.flip_at, "flip"), (plan.drop_at, "drop")):
            due = [(a, n) for a, n in lst if a <= t]
            if not due:
                continue
            lst[:] = [(a, n) for a, n in lst if a > t]
            n = sum(c for _, c in due)
            if kind == "flip":
                for i in range(min(n, len(buf))):
                    buf[i] ^= 1 << int(rng.integers(8))
                    st.flipped += 1
                if n > len(buf):
                    lst.append((t, n - len(buf)))  # the rest hit the next bytes out
            else:
                k = min(n, len(buf))
                del buf[:k]
                st.dropped += k
                if n > k:
                    lst.append((t, n - k))
        return buf
