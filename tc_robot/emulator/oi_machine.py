"""CreateOI: the robot's Open Interface as a sans-I/O state machine.

Bytes from the host go in with `receive(data, t)`; robot output comes out of `poll(t)`. Times are
arguments (seconds); nothing here reads a clock or touches a port. Sensor values come from a
`SensorSource` (the physics); the machine owns what the firmware owns: the mode, the command
parser, the distance/angle accumulators, the encoder registers, the stream schedule and the quirks.

Mode rules follow the Create 2 OI spec (p7): Off listens only for Start (and Reset); Safe and Full
are reachable from Passive/Safe/Full; Safe falls back to Passive (motors stopped) on a wheel drop, a
cliff while driving forward (or backward on a tight turn) or a powered charger; actuators are
ignored in Off and Passive; Passive sleeps after 5 minutes without a command, and a sleeping robot
only wakes on a BRC pulse (`wake()`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

from tc_robot.core.oi import packets as P
from tc_robot.core.oi.commands import BAUD_CODES, command_length
from tc_robot.core.oi.stream import encode_stream_frame

STREAM_PERIOD = 0.015
PASSIVE_SLEEP_S = 300.0
BAUD_SETTLE_S = 0.1  # the spec asks the host to wait 100 ms after Baud; bytes inside are lost
MAX_WHEEL_MM_S = 500
MAX_RADIUS_MM = 2000
ANGLE_BUG_FACTOR = 0.324056

# Actuator opcodes: ignored (and counted) in Off and Passive.
ACTUATORS = frozenset({137, 138, 139, 141, 144, 145, 146, 147, 151, 162, 163, 164})
# Cleaning / demo opcodes: the real robot switches to Passive and runs a behaviour we do not model.
TO_PASSIVE = frozenset({133, 134, 135, 136, 143})
# Reading sensors does not count as activity for the Passive sleep timer (see open-interface.md 2.5).
NOT_ACTIVITY = frozenset({142, 149})

# Packets the firmware answers from its own state (see _getter), not from the sensors.
OWN_PACKETS = frozenset({19, 20, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44})

# Reset timing observed on real robots (YARC): ~1 s bootloader, ~3 s banner, ~4 s version.
RESET_BANNER = (
    (1.0, b"bl-start\r\n"),
    (
        3.0,
        b"STR730\r\nbootloader id: #x47186549 82ECCFFF\r\nbootloader rev: #x0001\r\n2007-05-14-1715-L   \r\n",
    ),
    (
        4.0,
        b"Roomba by iRobot!\r\nstr730\r\n2015-08-24-1648-L   \r\nr3_robot/tags/release-{fw}:5678 CLEAN\r\n",
    ),
)


class Mode(IntEnum):
    OFF = P.MODE_OFF
    PASSIVE = P.MODE_PASSIVE
    SAFE = P.MODE_SAFE
    FULL = P.MODE_FULL


# Plain names for the hot paths (an Enum attribute lookup costs several times a global's).
_PASSIVE = Mode.PASSIVE
_DRIVING = (Mode.SAFE, Mode.FULL)


class SensorSource(Protocol):
    """What the physics offers the firmware: raw values of the leaf packets it models."""

    def sensor_value(self, packet_id: int) -> int: ...


@dataclass
class Quirks:
    """Firmware quirks in effect (resolved from the profile plus explicit overrides)."""

    mode_off_by_one: bool = False
    angle_bug: bool = False  # angle reported as degrees * 0.324056 (firmware <= 3.4.0)
    angle_bug_factor: float = ANGLE_BUG_FACTOR
    # Distance wrong before 3.3.0. What the real bug does is undocumented; we report the right
    # wheel's travel instead of the mean, so a driver that trusts 19 while turning goes wrong.
    distance_bug: bool = False
    # Create 1 behaviour (Tekkotsu bug): the sub-unit remainder is dropped at each read, so slow
    # turns read 0. Off by default: with it, Create 1 heading from packet 20 drifts badly.
    truncate_deltas: bool = False
    # The encoders are not quadrature: they count in the commanded direction (spec p30). Off by
    # default because a driver decelerating from reverse then sees counts go the wrong way.
    encoder_direction_from_command: bool = False
    ir_none_value: int = 0
    passive_sleep_s: float = PASSIVE_SLEEP_S

    NAMES = (
        "mode_off_by_one",
        "angle_bug",
        "distance_bug",
        "truncate_deltas",
        "encoder_direction_from_command",
        "no_sleep",
    )

    @classmethod
    def resolve(cls, profile, overrides: dict | None = None) -> Quirks:
        """Profile defaults (firmware-version rules) then overrides ({name: bool | value})."""
        pq = profile.quirks
        fw = _version_tuple(profile.firmware_version)
        q = cls(
            mode_off_by_one=bool(pq.mode_off_by_one),
            angle_bug=pq.angle_bug_max_firmware is not None
            and fw <= _version_tuple(pq.angle_bug_max_firmware),
            angle_bug_factor=float(pq.angle_bug_factor or ANGLE_BUG_FACTOR),
            distance_bug=pq.distance_bug_below_firmware is not None
            and fw < _version_tuple(pq.distance_bug_below_firmware),
            ir_none_value=int(pq.ir_none_value),
        )
        for name, value in (overrides or {}).items():
            if name == "no_sleep":
                q.passive_sleep_s = math.inf if value else PASSIVE_SLEEP_S
            elif name in cls.NAMES or name == "passive_sleep_s":
                setattr(q, name, value)
            else:
                raise ValueError(f"quirks: unknown quirk {name!r} (known: {', '.join(cls.NAMES)})")
        return q


def _version_tuple(v) -> tuple[int, ...]:
    if v is None:
        return ()
    if isinstance(v, tuple | list):
        return tuple(int(x) for x in v)
    return tuple(int(x) for x in str(v).strip().lstrip("v").split(".") if x.isdigit())


@dataclass
class OIStats:
    commands: int = 0  # complete commands executed (or ignored) by the parser
    ignored: int = 0  # complete commands not allowed in the current mode (actuators in Passive...)
    unknown: int = 0  # bytes that are not an opcode of this profile
    frames: int = 0
    sensor_replies: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    lost_in: int = 0  # bytes lost while asleep, resetting or settling after a Baud change
    safety_stops: int = 0
    overrun_frames: int = 0  # frames longer than the 15 ms slot at the current baud

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class Drive:
    """What the firmware was last asked for (packets 39-42) and the wheel targets it derived."""

    velocity: int = 0
    radius: int = 0
    right: float = 0.0
    left: float = 0.0


def drive_to_wheels(velocity: int, radius: int, wheel_base_mm: float) -> tuple[float, float]:
    """Drive (137) velocity+radius to (right, left) wheel speeds, mm/s (spec p13).

    Positive radius with positive velocity turns left. When the outer wheel would exceed 500 mm/s
    both are scaled down (the spec: some arcs cannot be driven at full speed).
    """
    v = max(-MAX_WHEEL_MM_S, min(MAX_WHEEL_MM_S, velocity))
    if radius in (32767, -32768, 32768):
        return float(v), float(v)
    if radius == -1:  # spin clockwise
        return float(-v), float(v)
    if radius in (0, 1):
        # 0 is no special value in the spec, and no arc either; like the Create, treat it as a turn
        # on the spot rather than divide by it (an estop's zero bytes complete a cut-off Drive so).
        return float(v), float(-v)
    r = max(-MAX_RADIUS_MM, min(MAX_RADIUS_MM, radius))
    half = wheel_base_mm / 2.0
    right = v * (r + half) / r
    left = v * (r - half) / r
    peak = max(abs(right), abs(left))
    if peak > MAX_WHEEL_MM_S:
        right, left = right * MAX_WHEEL_MM_S / peak, left * MAX_WHEEL_MM_S / peak
    return right, left


def _s16(hi: int, lo: int) -> int:
    v = (hi << 8) | lo
    return v - 0x10000 if v & 0x8000 else v


def _wrap16(v: int) -> int:
    return ((v + 0x8000) & 0xFFFF) - 0x8000


@dataclass
class _Stream:
    ids: tuple[int, ...] = ()
    running: bool = False
    next_t: float = math.inf
    members: tuple[int, ...] = ()


class CreateOI:
    """The Open Interface of one robot. Drive the wheels from `wheel_targets`; feed it odometry."""

    def __init__(
        self,
        profile,
        sensors: SensorSource,
        *,
        quirks: Quirks | None = None,
        mode: Mode = Mode.OFF,
    ) -> None:
        self.profile = profile
        self.sensors = sensors
        self.quirks = quirks or Quirks.resolve(profile)
        self.protocol = getattr(profile, "protocol", None) or (
            "v3" if profile.odometry == "encoders" else "v2"
        )
        self.opcodes: frozenset[int] = frozenset(profile.opcodes)
        self.packet_ids: frozenset[int] = P.V3_IDS if self.protocol == "v3" else P.V2_IDS
        self.wheel_base_mm = profile.wheel_base_m * 1000.0
        self._mm_per_count = profile.metres_per_count * 1000.0
        self.mode = mode
        self.baud = int(profile.baud)
        self.stats = OIStats()
        self.drive = Drive()
        self.asleep = False
        self.on_baud: Callable[[int], None] | None = None  # transport hook
        self._buf = bytearray()
        self._out = bytearray()
        self._stream = _Stream()
        self._last_activity = 0.0
        self._deaf_until = -math.inf
        self._reset_banner: list[tuple[float, bytes]] = []
        self._dist_mm = 0.0  # accumulated since the last report of 19
        self._angle_deg = 0.0
        self._enc_left = 0.0  # cumulative counts (float: whole counts are reported)
        self._enc_right = 0.0
        self._plans: dict[tuple[int, ...], list[tuple[int, Callable[[], int]]]] = {}
        self._frame_encoders: dict[tuple[int, ...], Callable[[], bytes]] = {}
        self.songs: dict[int, bytes] = {}
        self.song_playing_until = -math.inf
        self.last_song = 0
        self.leds = (0, 0, 0)
        self.motors = 0

    # ---- inputs from the physics ---------------------------------------------------------------
    def on_wheel_travel(self, right_mm: float, left_mm: float) -> None:
        """Wheel surface travel measured by the motors' encoders during one physics step."""
        mpc = self._mm_per_count
        q = self.quirks
        if q.encoder_direction_from_command:
            right_mm = math.copysign(abs(right_mm), self.drive.right or 1.0)
            left_mm = math.copysign(abs(left_mm), self.drive.left or 1.0)
        floor = math.floor
        er, el = self._enc_right, self._enc_left
        r0, l0 = floor(er), floor(el)
        er += right_mm / mpc
        el += left_mm / mpc
        self._enc_right, self._enc_left = er, el
        # Distance and angle are computed by the firmware from whole encoder counts.
        dr = (floor(er) - r0) * mpc
        dl = (floor(el) - l0) * mpc
        self._dist_mm += dr if q.distance_bug else (dr + dl) / 2.0
        self._angle_deg += math.degrees((dr - dl) / self.wheel_base_mm)

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """(left, right) cumulative whole counts, not wrapped."""
        return math.floor(self._enc_left), math.floor(self._enc_right)

    def safety_event(self, t: float, *, wheel_drop: bool, cliff: bool, charger: bool) -> bool:
        """Safe mode's reflexes; returns True when it dropped to Passive and stopped the motors."""
        if self.mode != Mode.SAFE:
            return False
        r, l_ = self.drive.right, self.drive.left
        forward = r + l_ > 0
        tight_back = r + l_ < 0 and abs(self._radius_mm()) < self.wheel_base_mm / 2.0 * 1.5
        if wheel_drop or charger or (cliff and (forward or tight_back)):
            self.mode = Mode.PASSIVE
            self._stop_actuators()
            self.stats.safety_stops += 1
            self._last_activity = t
            return True
        return False

    def _radius_mm(self) -> float:
        r, l_ = self.drive.right, self.drive.left
        if r == l_:
            return math.inf
        return self.wheel_base_mm / 2.0 * (r + l_) / (r - l_)

    @property
    def wheel_targets(self) -> tuple[float, float]:
        """(right, left) mm/s the speed controllers aim for; zero unless Safe or Full."""
        if self.mode in _DRIVING and not self.asleep:
            return self.drive.right, self.drive.left
        return 0.0, 0.0

    # ---- host bytes ----------------------------------------------------------------------------
    def receive(self, data: bytes, t: float) -> None:
        self.stats.bytes_in += len(data)
        self._check_sleep(t)
        if self.asleep or t < self._deaf_until:
            self.stats.lost_in += len(data)
            return
        self._buf += data
        while self._buf:
            n = self._command_size()
            if n is None or n > len(self._buf):
                return  # waiting for the rest, as the real firmware does
            if n < 0:
                self.stats.unknown += 1
                del self._buf[:1]
                continue
            cmd = bytes(self._buf[:n])
            del self._buf[:n]
            self.stats.commands += 1
            self._execute(cmd, t)
            if t < self._deaf_until:  # Baud or Reset: the rest of this chunk is lost
                self.stats.lost_in += len(self._buf)
                self._buf.clear()
                return

    @property
    def pending_output(self) -> bool:
        return bool(self._out)

    @property
    def waiting(self) -> int:
        """Bytes of an incomplete command held by the parser."""
        return len(self._buf)

    def _command_size(self) -> int | None:
        op = self._buf[0]
        if self.mode == Mode.OFF and op not in (128, 7):
            return -1  # Off listens only for Start (and Reset)
        if op not in self.opcodes:
            return -1
        return command_length(bytes(self._buf[:3]), self.protocol)

    def _execute(self, cmd: bytes, t: float) -> None:
        op = cmd[0]
        if op not in NOT_ACTIVITY:
            self._last_activity = t
        mode = self.mode
        if op in ACTUATORS and mode not in (Mode.SAFE, Mode.FULL):
            self.stats.ignored += 1
            return
        if op == 128:
            self.mode = Mode.PASSIVE
            self._stop_actuators()
        elif op in (130, 131):
            self.mode = Mode.SAFE
        elif op == 132:
            self.mode = Mode.FULL
        elif op in TO_PASSIVE:
            self.mode = Mode.PASSIVE
            self._stop_actuators()
            if op == 133:  # Power: the robot powers down (asleep until a BRC pulse)
                self.asleep = True
                self._stream.running = False
        elif op == 173:
            self.mode = Mode.OFF
            self._stop_actuators()
            self._stream = _Stream()
        elif op == 7:
            self._reset(t)
        elif op == 129:
            rate = BAUD_CODES.get(cmd[1])
            if rate is None:
                self.stats.ignored += 1
                return
            self.baud = rate
            self._deaf_until = t + BAUD_SETTLE_S
            if self.on_baud is not None:
                self.on_baud(rate)
        elif op == 137:
            v, r = _s16(cmd[1], cmd[2]), _s16(cmd[3], cmd[4])
            if cmd[3] == 0x80 and cmd[4] == 0:
                r = 32767  # 0x8000 = straight (stored as 32767 for packet 40's signed range)
            right, left = drive_to_wheels(v, r, self.wheel_base_mm)
            self.drive = Drive(v, r, right, left)
        elif op == 145:
            right = max(-MAX_WHEEL_MM_S, min(MAX_WHEEL_MM_S, _s16(cmd[1], cmd[2])))
            left = max(-MAX_WHEEL_MM_S, min(MAX_WHEEL_MM_S, _s16(cmd[3], cmd[4])))
            self.drive = Drive(int((right + left) / 2), 0, float(right), float(left))
        elif op == 146:
            # PWM has no speed loop; we map full duty to the top speed (a stand-in for the motor model).
            pr = max(-255, min(255, _s16(cmd[1], cmd[2])))
            pl = max(-255, min(255, _s16(cmd[3], cmd[4])))
            right, left = pr / 255 * MAX_WHEEL_MM_S, pl / 255 * MAX_WHEEL_MM_S
            self.drive = Drive(int((right + left) / 2), 0, right, left)
        elif op == 138:
            self.motors = cmd[1]
        elif op == 139:
            self.leds = (cmd[1], cmd[2], cmd[3])
        elif op == 140:
            self.songs[cmd[1]] = cmd[3:]
        elif op == 141:
            notes = self.songs.get(cmd[1], b"")
            self.last_song = cmd[1]
            self.song_playing_until = t + sum(notes[1::2]) / 64.0
        elif op == 142:
            self._reply(cmd[1:2])
        elif op == 149:
            self._reply(cmd[2:])
        elif op == 148:
            self._start_stream(cmd[2:], t)
        elif op == 150:
            s = self._stream
            if cmd[1] == 0:
                s.running = False
            elif s.ids and not s.running:
                s.running = True
                s.next_t = t + STREAM_PERIOD
        # 165 buttons, 167 schedule, 168 day/time and Create 1's scripting: accepted, no effect.

    def _stop_actuators(self) -> None:
        self.drive = Drive()
        self.motors = 0

    def _reset(self, t: float) -> None:
        self.mode = Mode.OFF
        self._stop_actuators()
        self._stream = _Stream()
        self.baud = int(self.profile.baud)
        self._dist_mm = self._angle_deg = 0.0
        fw = str(self.profile.firmware_version).encode()
        self._reset_banner = [(t + dt, text.replace(b"{fw}", fw)) for dt, text in RESET_BANNER]
        self._deaf_until = self._reset_banner[-1][0]  # booting: input is lost until the banner ends

    def wake(self, t: float) -> None:
        """A BRC pulse: wakes a sleeping robot (into Passive) and restarts its sleep timer."""
        if self.asleep:
            self.asleep = False
            self.mode = Mode.PASSIVE
        self._last_activity = t

    def _check_sleep(self, t: float) -> None:
        if (
            self.mode == Mode.PASSIVE
            and not self.asleep
            and t - self._last_activity >= self.quirks.passive_sleep_s
        ):
            self.asleep = True
            self._stream.running = False

    # ---- replies and stream --------------------------------------------------------------------
    def _valid_ids(self, ids: bytes) -> bool:
        return all(i in self.packet_ids for i in ids)

    def _reply(self, ids: bytes) -> None:
        if not self._valid_ids(ids):
            self.stats.ignored += 1  # the real robot's answer to unknown ids is undocumented
            return
        values = self._values(P.expand(ids))
        out = b"".join(P.encode_value(m, values[m]) for m in P.expand(ids))
        self._out += out
        self.stats.sensor_replies += 1

    def _start_stream(self, ids: bytes, t: float) -> None:
        if not ids:
            self._stream = _Stream()
            return
        if not self._valid_ids(ids):
            self.stats.ignored += 1
            return
        self._stream = _Stream(tuple(ids), True, t + STREAM_PERIOD, P.expand(ids))

    def next_output_time(self, now: float) -> float:
        """`now` when output is pending, else next_due()."""
        return now if self._out else self.next_due()

    def next_due(self) -> float:
        """Time of the next output this machine will produce on its own (inf if none)."""
        due = self._stream.next_t if self._stream.running and not self.asleep else math.inf
        if self._reset_banner:
            due = min(due, self._reset_banner[0][0])
        return due

    def poll(self, t: float) -> bytes:
        """Robot output due by time t: pending replies, stream frames, boot banner lines."""
        if self.mode == _PASSIVE:
            self._check_sleep(t)
        while self._reset_banner and self._reset_banner[0][0] <= t:
            self._out += self._reset_banner.pop(0)[1]
        s = self._stream
        frame = b""
        if s.running and s.next_t <= t and not self.asleep:
            # One frame per poll even if several slots passed: the caller polls every physics step;
            # a late caller gets the current values once rather than stale duplicates.
            frame = self.frame()
            self.stats.frames += 1
            if len(frame) * 10 > self.baud * STREAM_PERIOD:
                self.stats.overrun_frames += 1
            s.next_t += STREAM_PERIOD
            if s.next_t <= t:  # the caller skipped slots: keep the 15 ms grid
                s.next_t += math.ceil((t - s.next_t) / STREAM_PERIOD + 1e-9) * STREAM_PERIOD
        elif not self._out:
            return b""  # nothing due (the common case between frames)
        if self._out:
            out = bytes(self._out + frame)
            self._out.clear()
        else:
            out = frame
        self.stats.bytes_out += len(out)
        return out

    def frame(self) -> bytes:
        s = self._stream
        enc = self._frame_encoders.get(s.ids)
        if enc is None:
            enc = self._frame_encoders[s.ids] = self._frame_encoder(s.ids)
        return enc()

    def _frame_encoder(self, ids: tuple[int, ...]) -> Callable[[], bytes]:
        """A function encoding one stream frame of `ids` from the current values.

        Same bytes as core.oi.stream.encode_stream_frame(ids, self._values(members)), the values
        read in the same order, but as one generated function: the getters' results go straight
        into one precompiled struct.pack with the id bytes as constants. The emulator builds a
        frame every 15 ms of emulated time; this is most of that cost apart from the sensors.
        """
        members = P.expand(ids)
        fmt = ">BB"
        for pid in ids:
            fmt += "B" + P.struct_format(P.expand((pid,)))[1:]
        st = struct.Struct(fmt)
        n = st.size - 2
        if n > 255 or len(set(members)) != len(members):
            # encode_stream_frame raises for the first; the second reads a repeated member once.
            return lambda: encode_stream_frame(ids, self._values(members))
        env: dict[str, object] = {"pack": st.pack, "error": struct.error, "bad": _bad_frame, "ids": ids}
        reads, args = [], []
        plan = self._plan(members)
        blocks = self._sensor_blocks()
        i = 0
        while i < len(plan):
            run = next((b for b in blocks if tuple(m for m, _ in plan[i : i + len(b)]) == b), None)
            if run is not None:  # several physics values in one call
                env[f"b{run[0]}"] = blocks[run]
                reads.append(f"    {', '.join(f'v{m}' for m in run)}, = b{run[0]}()")
                i += len(run)
                continue
            m, fn = plan[i]
            env[f"g{m}"] = fn
            reads.append(f"    v{m} = g{m}()")
            i += 1
        for pid in ids:
            args.append(str(pid))
            args.extend(f"v{m}" for m in P.expand((pid,)))
        values = ", ".join(f"{m}: v{m}" for m in members)
        src = "\n".join(
            [
                "def encode():",
                *reads,
                "    try:",
                f"        out = pack({P.STREAM_HEADER}, {n}, {', '.join(args)})",
                "    except error:",
                f"        bad(ids, {{{values}}})",
                "        raise",
                "    return out + bytes(((-sum(out)) & 0xFF,))",
            ]
        )
        exec(compile(src, f"<stream frame {list(ids)}>", "exec"), env)  # the text is ours, built above
        return env["encode"]  # type: ignore[return-value]

    @property
    def stream_ids(self) -> tuple[int, ...]:
        return self._stream.ids if self._stream.running else ()

    def _values(self, members: tuple[int, ...]) -> dict[int, int]:
        return {m: fn() for m, fn in self._plan(members)}

    def _plan(self, members: tuple[int, ...]) -> list[tuple[int, Callable[[], int]]]:
        plan = self._plans.get(members)
        if plan is None:
            # Resolved once per packet list: a stream frame then costs one call per member.
            plan = [(m, self._getter(m)) for m in dict.fromkeys(members)]
            self._plans[members] = plan
        return plan

    def _getter(self, pid: int) -> Callable[[], int]:
        q = self.quirks
        own: dict[int, Callable[[], int]] = {
            19: lambda: self._take_delta("_dist_mm", 1.0),
            20: lambda: self._take_delta("_angle_deg", q.angle_bug_factor if q.angle_bug else 1.0),
            35: lambda: min(255, int(self.mode) + (1 if q.mode_off_by_one else 0)),
            36: lambda: self.last_song,
            37: lambda: 0,  # songs are not timed; reported as not playing
            38: lambda: len(self._stream.ids) if self._stream.running else 0,
            39: lambda: self.drive.velocity,
            40: lambda: self.drive.radius,
            41: lambda: int(self.drive.right),
            42: lambda: int(self.drive.left),
            43: lambda: _wrap16(math.floor(self._enc_left)),
            44: lambda: _wrap16(math.floor(self._enc_right)),
        }
        assert own.keys() == OWN_PACKETS
        if pid in own:
            return own[pid]
        make = getattr(self.sensors, "sensor_getter", None)
        fn = make(pid) if make is not None else (lambda: self.sensors.sensor_value(pid))
        if pid == 17 and q.ir_none_value:
            raw = fn
            return lambda: raw() or q.ir_none_value
        return fn

    def _sensor_blocks(self) -> dict[tuple[int, ...], Callable[[], list[int]]]:
        """The physics' multi-packet getters usable as they are (no packet of theirs is answered
        by this machine or adjusted by a quirk)."""
        get = getattr(self.sensors, "sensor_blocks", None)
        if get is None:
            return {}
        mine = OWN_PACKETS | ({17} if self.quirks.ir_none_value else set())
        return {run: fn for run, fn in get().items() if not mine.intersection(run)}

    def _value(self, pid: int) -> int:
        return self._getter(pid)()

    def _take_delta(self, attr: str, scale: float) -> int:
        acc = getattr(self, attr)
        value = int(acc * scale)  # toward zero, like the firmware's integer registers
        # Keep the unreported remainder (in true units) unless the Create 1 truncation quirk is on.
        rest = 0.0 if self.quirks.truncate_deltas else acc - value / scale if scale else 0.0
        setattr(self, attr, rest)
        return max(-32768, min(32767, value))  # capped, per the spec


def _bad_frame(ids: tuple[int, ...], values: dict[int, int]) -> None:
    """A value did not fit its packet: the reference encoder raises naming the packet."""
    encode_stream_frame(ids, values)


__all__ = ["CreateOI", "Mode", "Quirks", "OIStats", "SensorSource", "drive_to_wheels"]
