"""Localizer: EKF over the pose (x, y, θ) fusing wheel odometry with the tether payout and bearing.

State x = (x, y, θ, s, β, δ, c₁x, c₁y, …), θ wrapped to (-π, π]: the pose, the odometry biases
(wheel scale, wheel base, left/right difference: odometry_model), and the cable's wrap corners
while it is wrapped (below). The biases are fixed for a run (tyres, floor, what the calibration
missed), so they are states with the calibration's priors, not noise: each turn the same way, each
straight leg, shows them again and the filter learns them, which leaves the random walk (k_*) only
the real slip. Predict from each stream frame's odometry increment, corrected by the biases
(odometry_model); two scalar measurements, each gated by its Mahalanobis distance before fusing:

Payout (the taut cable's length from S over the planner's corners c_0 = S, ..., c_k):
    z = payout_m          h(x) = Σ|c_i+1 - c_i| + r,   r = |p - c_k|,  p = (x, y)
    H = [(x - cx)/r, (y - cy)/r, 0, 0…]      R = σ_payout²
Bearing (cable angle at the robot relative to heading; the cable leaves towards c_k):
    z = bearing_rad       h(x) = wrap(atan2(cy - y, cx - x) - θ)
    H = [(cy - y)/r², -(cx - x)/r², -1, 0…]  R = σ_bearing²
Both: y = wrap?(z - h), S = H P Hᵀ + R, d² = yᵀ S⁻¹ y (solve, not inv); reject when d² > gate².

The payout alone only constrains the range from the last corner; the direction perpendicular to the
cable is held by odometry (and by the bearing, which observes it through θ).

Wrap corners. The cable model wraps over obstacle CELLS, but a real obstacle rarely fills its cells:
the true wrap point lies somewhere inside them, up to a cell away from the cell corner. A corner
error barely moves the payout (∂z/∂c = u_in - u_out, small for a slight bend) but turns the bearing
by |Δc|/r, and fifty readings a second of the same bias pull the heading over. So when the caller
hands in the cable's corners through `track_corners`, each joins the state (corner_slice), with
the cell corner as its prior: payout and bearing then estimate them together with the pose
(landmarks of EKF-SLAM). A corner stays in the state, correlations and all, while the cable holds
it: an earlier corner's error is the same at every reading, and fused as white noise on the payout
fifty times a second it would be averaged away (the filter sure of a range it does not know). A
corner the cable lets go of is remembered (a little wider) for its next wrap. Its prior is the
caller's (the cell corner, or where the robot met the obstacle's faces). The last corner, whose
readings keep failing the gate (the model wrapped a different corner of the real obstacle), is
re-seeded wide, so that the cable moves it and not the pose; a bearing through a corner too
uncertain for its distance is not fused (atan2 is far from linear over that spread).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tc_robot.core import odometry_model as om
from tc_robot.core.calibration import Calibration
from tc_robot.core.ekf_adapter import EkfAdapter
from tc_robot.core.oi import odometry as oi_odometry

Point = tuple[float, float]
# A model corner → where the real one is thought to be: mean (2,) and covariance (2, 2).
CornerPrior = Callable[[Point], tuple[np.ndarray, np.ndarray]]
Box = tuple[float, float, float, float]  # x0, y0, x1, y1

PKT_DISTANCE, PKT_ANGLE, PKT_LEFT_ENC, PKT_RIGHT_ENC = 19, 20, 43, 44

# State layout. The biases sit right after the pose so that the state without corners is always
# x[:N_STATE]; the cable's wrap corners follow, two each, in the cable's order from S.
POSE = slice(0, 3)
THETA = 2
BIAS = slice(3, 3 + om.N_BIAS)
N_STATE = BIAS.stop  # without corners


def corner_slice(j: int) -> slice:
    """Where the cable's j-th wrap corner (0 = the one nearest S) is in the state."""
    return slice(N_STATE + 2 * j, N_STATE + 2 * j + 2)


CORNERS = slice(N_STATE, None)  # all of them

# A corner in the state may drift a little while the robot moves: where the cable model wraps a
# cell and the real cable still runs straight (or the reverse), the best-fitting "corner" moves.
CORNER_WALK_M2_PER_M = 0.02**2
CORNER_KEY_DIGITS = 6
# A corner in the state whose readings are gated out this many times in a row is not where it was
# thought (the model wrapped a different corner of the real obstacle, or learnt the wrong one):
# it is re-seeded this wide, so the cable moves it rather than the pose.
CORNER_RESEED_AFTER = 10
CORNER_RESEED_SIGMA_M = 0.25
# What a corner learnt on an earlier wrap loses when the cable lets go of it (σ added each axis).
CORNER_RELEARN_M = 0.03
# How far (squared sigmas of the pose) a corner held in its box may move the pose with it.
CLAMP_POSE_NIS = 9.0

# Below this range from the last corner the payout/bearing Jacobians blow up (the cone tip of
# |p - c|): skip such updates rather than fuse a linearisation that is wrong.
MIN_RANGE_M = 0.05
# Whether readings through the state's corners may move the odometry biases (see _fuse).
BIAS_LEARNT_VIA_CORNERS = False
# A bearing whose predicted spread is wider than this is not fused (see on_bearing).
BEARING_MAX_SIGMA_RAD = 0.15


@dataclass(frozen=True, slots=True)
class UpdateResult:
    kind: str  # "payout" | "bearing"
    accepted: bool
    innovation: float  # y = z ⊖ h(x), before the update
    nis: float  # d² = yᵀ S⁻¹ y (nan when skipped)
    sigma: float  # sqrt(S), the innovation's predicted 1σ
    reason: str = ""  # "" | "gated" | "disabled" | "degenerate"


@dataclass(frozen=True)
class Health:
    nis_last: float
    innovation_last: float
    rejected_payout: int
    rejected_bearing: int
    accepted_payout: int
    accepted_bearing: int
    consecutive_rejected_payout: int
    corner_reseeds: int
    pose: tuple[float, float, float]
    cov: np.ndarray

    def nees(self, truth: Sequence[float], dims: str = "xy") -> float:
        return nees(self.pose, self.cov, truth, dims)


def nees(pose: Sequence[float], cov: np.ndarray, truth: Sequence[float], dims: str = "xy") -> float:
    """Normalised estimation error squared eᵀ P⁻¹ e over xy (2 dof) or xyt (3 dof)."""
    e = np.array([pose[0] - truth[0], pose[1] - truth[1], om.wrap_angle(pose[2] - truth[2])])
    n = 2 if dims == "xy" else 3
    e = e[:n]
    return float(e @ np.linalg.solve(cov[:n, :n], e))


def bias_prior_var(cal: Calibration) -> tuple[float, float, float]:
    """Prior variances of the biases (s, β, δ), in odometry_model's order."""
    var = [0.0] * om.N_BIAS
    var[om.BIAS_SCALE] = cal.sigma_wheel_scale**2
    var[om.BIAS_BASE] = cal.sigma_wheel_base**2
    var[om.BIAS_DIFF] = cal.sigma_wheel_diff**2
    return (var[0], var[1], var[2])


def odometry_params(profile: Any, cal: Calibration) -> om.OdometryParams:
    return om.OdometryParams(
        mode=str(profile.odometry),
        metres_per_count=float(profile.metres_per_count),
        wheel_base_m=cal.wheel_base(profile),
        firmware_wheel_base_m=float(profile.wheel_base_m),
        scale_left=cal.wheel_scale_left,
        scale_right=cal.wheel_scale_right,
        k_dist=cal.k_dist,
        k_rot=cal.k_rot,
        k_slip=cal.k_slip,
    )


class FrameOdometry:
    """Turns one stream frame's raw packet values into a body-frame increment (or None).

    Encoders: the first frame only sets the reference; deltas are minimal signed 16-bit.
    Distance/angle: each frame already is a delta; the angle gets the firmware correction.
    """

    def __init__(self, profile: Any, params: om.OdometryParams, firmware: Any = None) -> None:
        self.profile = profile
        self.params = params
        self.firmware = firmware  # from the Reset banner if read; None = the profile's assumption
        self._last: tuple[int, int] | None = None

    def increment(self, frame: Mapping[int, int]) -> om.Increment | None:
        p = self.params
        if p.mode == "encoders":
            if PKT_LEFT_ENC not in frame or PKT_RIGHT_ENC not in frame:
                return None
            enc = (int(frame[PKT_LEFT_ENC]), int(frame[PKT_RIGHT_ENC]))
            last, self._last = self._last, enc
            if last is None:
                return None
            dl = oi_odometry.encoder_delta(enc[0], last[0])
            dr = oi_odometry.encoder_delta(enc[1], last[1])
            return om.increment_from_counts(dl, dr, p)
        if PKT_DISTANCE not in frame or PKT_ANGLE not in frame:
            return None
        angle = math.radians(oi_odometry.angle_deg(int(frame[PKT_ANGLE]), self.firmware, self.profile))
        return om.increment_from_distance_angle(float(frame[PKT_DISTANCE]), angle, p)

    def reset(self) -> None:
        self._last = None


class Localizer:
    def __init__(
        self,
        profile: Any,
        calibration: Calibration,
        base: Point,
        theta0: float = 0.0,
        *,
        use_payout: bool = True,
        use_bearing: bool = True,
        sigma_xy0: float = 0.01,
        sigma_theta0: float = 0.02,
        firmware: Any = None,
    ) -> None:
        self.profile = profile
        self.calibration = calibration
        self.params = odometry_params(profile, calibration)
        self.use_payout = use_payout
        self.use_bearing = use_bearing
        self._odo = FrameOdometry(profile, self.params, firmware)
        x0 = np.zeros(N_STATE)
        x0[POSE] = (float(base[0]), float(base[1]), om.wrap_angle(theta0))
        P0 = np.diag([sigma_xy0**2, sigma_xy0**2, sigma_theta0**2, *bias_prior_var(calibration)])
        self._ekf = EkfAdapter(x0, P0)
        self._k_bias = calibration.k_bias
        self._dr: om.Pose = (x0[0], x0[1], x0[2])  # dead reckoning, same calibration
        self._R_payout = np.array([[calibration.sigma_payout_m**2]])
        self._R_bearing = np.array([[calibration.sigma_bearing_rad**2]])
        self._gate2 = calibration.gate_sigmas**2
        self._nis_last = math.nan
        self._innovation_last = math.nan
        self._counts = {
            "accepted_payout": 0,
            "rejected_payout": 0,
            "accepted_bearing": 0,
            "rejected_bearing": 0,
            "accepted_wall": 0,
            "rejected_wall": 0,
        }
        self._consecutive_rejected_payout = 0
        self._corner_rejects: dict[str, int] = {}
        self.corner_reseeds = 0
        self.t_last: float | None = None
        # The keys of the wrap corners in the state (in order), and what is known of the ones that
        # left it.
        self._corners: list[Point] = []
        self._corner_learnt: dict[Point, tuple[np.ndarray, np.ndarray]] = {}
        self._blanks: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # --- prediction ---------------------------------------------------------------------------
    def on_odometry(self, frame_values: Mapping[int, int], t: float) -> None:
        self.t_last = t
        inc = self._odo.increment(frame_values)
        if inc is None:
            return
        self.predict(inc)

    def predict(self, inc: om.Increment) -> None:
        """x ← f(x, u);  P ← F P Fᵀ + G M Gᵀ  (no motion, no growth).

        The pose moves by the increment as the biases correct it; the biases and the corner stay
        (each with its small random walk); dead reckoning takes the increment as it is.
        """
        self._dr = om.arc_step(self._dr, inc)
        if inc.ds == 0.0 and inc.dtheta == 0.0:
            return
        x = self._ekf.x
        # As Python floats: the same IEEE arithmetic as on numpy scalars, several times faster.
        pose = (float(x[0]), float(x[1]), float(x[2]))
        s, beta, delta = x[BIAS].tolist()
        moved, F_top, Q_pose = om.predict_terms_biased(pose, (s, beta, delta), inc, self.params)
        n = len(x)
        eye, zeros = self._blank(n)
        F = eye.copy()
        F[POSE, :N_STATE] = F_top  # ∂pose'/∂(pose, biases); the rest stays put
        Q = zeros.copy()
        Q[POSE, POSE] = Q_pose
        if self._k_bias > 0.0:
            # Per metre of wheel travel: turning in place wears the biases in as much as driving.
            travel = abs(inc.ds) + 0.5 * self.params.wheel_base_m * abs(inc.dtheta)
            Q[BIAS, BIAS] = eye[BIAS, BIAS] * (self._k_bias * travel)
        if n > N_STATE:  # the corners do not move with the robot
            Q[CORNERS, CORNERS] = eye[CORNERS, CORNERS] * (CORNER_WALK_M2_PER_M * abs(inc.ds))
        x_new = x.copy()
        x_new[POSE] = moved
        self._ekf.predict(x_new, F, Q)

    def _blank(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        # I and 0 of the state's size, made once per size: np.eye every frame was a tenth of predict.
        b = self._blanks.get(n)
        if b is None:
            b = self._blanks[n] = (np.eye(n), np.zeros((n, n)))
        return b

    # --- wrap corners -------------------------------------------------------------------------
    def track_corners(
        self, anchors: Sequence[Point], prior: float | CornerPrior
    ) -> tuple[list[Point], float]:
        """The cable model's S and wrap corners (cell corners) → the corners as estimated.

        Every corner of the cable is in the state, in the cable's order: one that is not yet joins
        it with what was learnt of it on an earlier wrap, or with its prior (`prior` maps a model
        corner to a mean and 2x2 covariance, or is a σ, isotropic about the corner itself); one
        the cable has let go of leaves it and is remembered, a little wider. Returns the corners
        to hand to on_payout/on_bearing, and the payout variance their uncertainty adds beyond
        the state's (none: all of it is in the state).
        """
        keys = [_corner_key(a) for a in anchors[1:]]
        if keys != self._corners:
            prior_of = prior if callable(prior) else _isotropic(float(prior))
            self._retrack(keys, anchors[1:], prior_of)
        return [(float(anchors[0][0]), float(anchors[0][1])), *self.corner_points()], 0.0

    def keep_within_reach(self, anchor: Point, reach: float) -> float:
        """Hold the position within `reach` of `anchor`: however the cable runs from there, the
        robot is no farther away than the cable is long. An estimate beyond is set on the circle
        as a perfect measurement of its range would set it (the estimate projection, the states
        correlated with the position moving with it); the covariance stays. Unlike a payout
        update through the cable model, this holds when the model is wrong (a phantom wrap, a
        corner learnt astray) and its readings are gated out. Returns how far the position moved.
        """
        x, P = self._ekf.x, self._ekf.P
        dx, dy = float(x[0]) - anchor[0], float(x[1]) - anchor[1]
        r = math.hypot(dx, dy)
        if r <= reach or r < MIN_RANGE_M:
            return 0.0
        H = np.zeros(len(x))
        H[0], H[1] = dx / r, dy / r
        step = _projection_step(P, H, reach - r)
        if step is None:
            return 0.0
        new = x + step
        new[THETA] = om.wrap_angle(new[THETA])
        self._ekf.set_state(new, P)
        return math.hypot(float(new[0] - x[0]), float(new[1] - x[1]))

    def keep_corners_within(self, boxes: Sequence[Box | None]) -> int:
        """Hold each tracked corner (in the cable's order) inside its box (x0, y0, x1, y1; sides
        may be infinite; None: no bound), where the real corner can be.

        The payout sees a corner only through the lengths either side of it: with a short leg
        from S, a corner can slide along the cable into free floor while the pose bends to fit
        (measured, random corridors 174: a corner 0.24 m from its cell corner, inside S's own
        cell, then one reading moved the pose 3.7 cm the wrong way and the robot wedged itself).
        A coordinate outside its box is set on the bound as a perfect measurement of it would
        set it (the estimate projection of constrained Kalman filtering): the pose moves with it
        through their correlation, unless that move is beyond 3 sigmas of the pose (the corner
        got there on a reading that no pose explains; carrying it over would throw the pose),
        and then only the corner moves. The covariance stays. Returns how many coordinates moved.
        """
        x, P = self._ekf.x.copy(), self._ekf.P
        moved = 0
        for j in range(len(self._corners)):
            sl = corner_slice(j)
            box = boxes[j] if j < len(boxes) else None
            if box is None:
                continue
            for axis, (lo, hi) in enumerate(((box[0], box[2]), (box[1], box[3]))):
                i = sl.start + axis
                v = float(x[i])
                b = min(max(v, lo), hi)
                if b == v:
                    continue
                H = np.zeros(len(x))
                H[i] = 1.0
                dx = _projection_step(P, H, b - v)
                if dx is None:
                    continue
                dp = dx[:2]
                if float(dp @ np.linalg.solve(P[:2, :2], dp)) <= CLAMP_POSE_NIS:
                    x = x + dx
                x[i] = b
                moved += 1
        if moved:
            self._ekf.set_state(x, P)
        return moved

    @property
    def corner_estimate(self) -> tuple[Point, np.ndarray] | None:
        """The cable's last wrap corner and its 2x2 covariance (None when the cable runs from S)."""
        if not self._corners:
            return None
        sl = corner_slice(len(self._corners) - 1)
        (cx, cy), P = self._ekf.x[sl], self._ekf.P
        return (float(cx), float(cy)), P[sl, sl].copy()

    def corner_points(self) -> list[Point]:
        """The cable's wrap corners as estimated now (track_corners' without S; nothing retracked)."""
        x = self._ekf.x
        cs = [x[corner_slice(k)] for k in range(len(self._corners))]
        return [(float(c[0]), float(c[1])) for c in cs]

    def corner_sigma(self, k: int) -> float:
        """The largest standard deviation of the estimate of the cable's wrap corner k (from 0);
        infinite if the state holds no such corner."""
        if not 0 <= k < len(self._corners):
            return math.inf
        sl = corner_slice(k)
        return math.sqrt(max(float(np.linalg.eigvalsh(self._ekf.P[sl, sl])[-1]), 0.0))

    def _retrack(self, keys: list[Point], model: Sequence[Point], prior_of: CornerPrior) -> None:
        """Make the state's corners `keys` (in order), keeping what is known of those already in.

        A corner stays in the state, with its correlations, for as long as the cable holds it:
        the earlier ones of a cable wrapped several times over are as uncertain as the last,
        and their error is the same at every reading (fused as noise it would be averaged away).
        """
        x, P = self._ekf.x, self._ekf.P
        old = {k: j for j, k in enumerate(self._corners)}
        for k, j in old.items():
            if k not in keys:
                # A corner the cable has let go of is remembered, a little wider, for the next
                # wrap: starting again from the cell corner would mean learning it again, and the
                # first readings against a corner a cell off bend the pose.
                sl = corner_slice(j)
                self._corner_learnt[k] = (x[sl].copy(), P[sl, sl] + np.eye(2) * CORNER_RELEARN_M**2)
        n = N_STATE + 2 * len(keys)
        x_new, P_new = np.zeros(n), np.zeros((n, n))
        src, dst = list(range(N_STATE)), list(range(N_STATE))  # what is carried over, and where
        for j, (k, q) in enumerate(zip(keys, model, strict=True)):
            sl = corner_slice(j)
            if k in old:
                i = corner_slice(old[k])
                src += [i.start, i.start + 1]
                dst += [sl.start, sl.start + 1]
            else:
                # A corner joining the state starts uncorrelated with the pose (slightly
                # optimistic when it was learnt on an earlier wrap).
                mean, cov = self._corner_learnt.get(k) or prior_of(q)
                x_new[sl], P_new[sl, sl] = mean, cov
        x_new[dst] = x[src]
        P_new[np.ix_(dst, dst)] = P[np.ix_(src, src)]
        if (keys[-1:] or None) != (self._corners[-1:] or None):
            self._corner_rejects = {}
        self._corners = keys
        self._ekf.set_state(x_new, P_new)

    def _forget_corners(self) -> tuple[np.ndarray, np.ndarray]:
        """Every corner leaves the state, remembered as it is: → the rest's x, P."""
        x, P = self._ekf.x.copy(), self._ekf.P.copy()
        for j, k in enumerate(self._corners):
            sl = corner_slice(j)
            self._corner_learnt[k] = (x[sl].copy(), P[sl, sl].copy())
        self._corners = []
        return x[:N_STATE], P[:N_STATE, :N_STATE]

    # --- measurements -------------------------------------------------------------------------
    def on_payout(
        self,
        payout_m: float,
        corners: Sequence[Point],
        t: float,
        extra_var: float = 0.0,
        via_corner: bool = True,
    ) -> UpdateResult:
        """extra_var: variance added to R for what the model does not know (corner positions).

        via_corner: with a wrap corner in the state, `corners` ends with it (the default) or
        leaves it off (the cable taken as not wrapped there yet: see `wrap_nis`).
        """
        self.t_last = t
        if not self.use_payout:
            return UpdateResult("payout", False, math.nan, math.nan, math.nan, "disabled")
        terms = self._payout_terms(corners, extra_var, via_corner)
        if terms is None:
            return UpdateResult("payout", False, math.nan, math.nan, math.nan, "degenerate")
        res = self._update("payout", payout_m, *terms, wrap=False)
        if res.accepted:
            self._consecutive_rejected_payout = 0
        elif res.reason == "gated":
            self._consecutive_rejected_payout += 1
        return res

    def on_bearing(
        self,
        bearing_rad: float,
        last_corner: Point,
        t: float,
        via_corner: bool = True,
    ) -> UpdateResult:
        self.t_last = t
        if not self.use_bearing:
            return UpdateResult("bearing", False, math.nan, math.nan, math.nan, "disabled")
        terms = self._bearing_terms(last_corner, via_corner)
        if terms is None:
            return UpdateResult("bearing", False, math.nan, math.nan, math.nan, "degenerate")
        y, S = self._innovation(bearing_rad, *terms, wrap=True)
        if S > BEARING_MAX_SIGMA_RAD**2:
            # The corner is too uncertain for its distance: over the spread of the prior atan2
            # is far from its tangent, and one update throws the corner across the room.
            return UpdateResult("bearing", False, y, math.nan, math.sqrt(S), "nonlinear")
        return self._fuse("bearing", bearing_rad, *terms, y, S)

    def wrap_nis(
        self, payout_m: float, bearing_rad: float | None, corners: Sequence[Point], extra_var: float
    ) -> tuple[float, float]:
        """Normalised innovations of the readings with the cable wrapped at the state's corner
        (`corners` as tracked) and with it still straight from the corner before.

        The model wraps over obstacle cells, the real cable over the smaller real obstacle: it
        wraps later and lets go earlier. While they disagree no fixed corner explains the
        readings, and fitting one anyway turns the heading; the caller fuses the better model.
        """
        out = []
        for via, pts in ((True, corners), (False, corners[:-1])):
            total = 0.0
            terms = self._payout_terms(pts, extra_var, via) if self.use_payout else None
            if terms is not None:
                y, S = self._innovation(payout_m, *terms, wrap=False)
                total += y * y / S
            terms = (
                self._bearing_terms(pts[-1], via) if self.use_bearing and bearing_rad is not None else None
            )
            if terms is not None:
                y, S = self._innovation(bearing_rad, *terms, wrap=True)
                total += y * y / S
            out.append(total)
        return out[0], out[1]

    def _payout_terms(
        self, corners: Sequence[Point], extra_var: float, via_corner: bool
    ) -> tuple[float, np.ndarray, np.ndarray] | None:
        x = self._ekf.x
        hx, H_pose = payout_model(x, corners)
        if H_pose is None:
            return None
        H = np.zeros(len(x))
        H[POSE] = H_pose
        used = len(corners) - 1  # the state's corners the cable runs over (all, or all but the last)
        if used == len(self._corners) - (0 if via_corner else 1):
            # ∂z/∂c_j = u(c_j - c_j-1) - u(c_j+1 - c_j), the robot being the last c_j+1.
            for j in range(used - 1):
                H[corner_slice(j)] = _unit(corners[j + 1], corners[j]) - _unit(corners[j + 2], corners[j + 1])
            if used:
                H[corner_slice(used - 1)] = _unit(corners[-1], corners[-2]) - H_pose[:2]
        R = self._R_payout if extra_var <= 0.0 else self._R_payout + extra_var
        return hx, H, R

    def _bearing_terms(
        self, last_corner: Point, via_corner: bool
    ) -> tuple[float, np.ndarray, np.ndarray] | None:
        x = self._ekf.x
        hx, H_pose = bearing_model(x, last_corner)
        if H_pose is None:
            return None
        H = np.zeros(len(x))
        H[POSE] = H_pose
        j = len(self._corners) - (1 if via_corner else 2)  # the corner the cable leaves from
        if j >= 0:  # the angle to c moves opposite to p
            H[corner_slice(j)] = -H_pose[:2]
        return hx, H, self._R_bearing

    def on_wall(self, normal: Point, offset: float, sigma: float, t: float) -> UpdateResult:
        """The robot's centre lies on the line n·p = offset (a wall seen or touched at a known place).

        z = offset, h(x) = nx·x + ny·y, H = [nx, ny, 0]; gated like the others, so a wall that is
        not where the map says (an obstacle not on its cell edge) is rejected, not fused.
        """
        self.t_last = t
        nx, ny = normal
        x = self._ekf.x
        hx = nx * x[0] + ny * x[1]
        H = np.zeros(len(x))
        H[0], H[1] = nx, ny
        return self._update("wall", offset, hx, H, np.array([[sigma * sigma]]), wrap=False)

    def widen_position(self, direction: Point, var: float) -> None:
        """P_xy += var·n nᵀ along the unit vector n: the position is less certain that way
        than the filter believed (the caller has two readings that agree against it)."""
        n = np.array([float(direction[0]), float(direction[1])])
        P = self._ekf.P.copy()
        P[:2, :2] += var * np.outer(n, n)
        self._ekf.set_state(self._ekf.x.copy(), P)

    def _innovation(
        self, z: float, hx: float, H: np.ndarray, R: np.ndarray, wrap: bool
    ) -> tuple[float, float]:
        """y = z ⊖ h(x) and its variance S = H P Hᵀ + R (scalar measurements)."""
        # Residual wrapped BEFORE gating (robot_localization #237: unwrapped yaw near ±π got gated).
        y = om.wrap_angle(z - hx) if wrap else z - hx
        return y, float(H @ self._ekf.P @ H) + R[0, 0]

    def _update(
        self, kind: str, z: float, hx: float, H: np.ndarray, R: np.ndarray, wrap: bool
    ) -> UpdateResult:
        return self._fuse(kind, z, hx, H, R, *self._innovation(z, hx, H, R, wrap))

    def _fuse(
        self, kind: str, z: float, hx: float, H: np.ndarray, R: np.ndarray, y: float, S: float
    ) -> UpdateResult:
        """Gate the innovation y (variance S) and, if it passes, fuse it."""
        d2 = y * y / S  # yᵀ S⁻¹ y; for dim_z = 1 the solve is a division
        sigma = math.sqrt(S)
        self._nis_last, self._innovation_last = d2, y
        # Through the last corner (what re-seeding is about) / through any corner of the state.
        via_corner = via_any = False
        if self._corners:
            via_corner = bool(H[corner_slice(len(self._corners) - 1)].any())
            via_any = bool(H[CORNERS].any())
        if d2 > self._gate2:
            self._counts[f"rejected_{kind}"] += 1
            if via_corner:
                self._corner_rejected(kind)
            return UpdateResult(kind, False, y, d2, sigma, "gated")
        if via_corner:
            self._corner_rejects[kind] = 0
        # Through a corner the state also estimates, the biases are only considered, not learnt:
        # the corner's walk lets a wrong wheel scale and a corner wandering round the robot's
        # path explain the readings together (a direction the readings barely see), and the EKF,
        # linearised at its estimate, grows sure of it and drifts along it. Readings of the cable
        # straight from S teach them.
        consider = BIAS if via_any and not BIAS_LEARNT_VIA_CORNERS else None
        self._ekf.update(np.array([z]), np.array([hx]), H.reshape(1, -1), R, np.array([y]), consider)
        x = self._ekf.x
        x[THETA] = om.wrap_angle(x[THETA])  # filterpy has no state_add: wrap the heading ourselves
        self._counts[f"accepted_{kind}"] += 1
        return UpdateResult(kind, True, y, d2, sigma)

    def _corner_rejected(self, kind: str) -> None:
        # Counted per kind: a wrong corner can fit the bearing now and then while every payout
        # misses it (a slight bend), and each accepted bearing must not restart the count.
        n = self._corner_rejects.get(kind, 0) + 1
        self._corner_rejects[kind] = n
        if n < CORNER_RESEED_AFTER:
            return
        self._corner_rejects = {}
        self.corner_reseeds += 1
        P = self._ekf.P.copy()
        sl = corner_slice(len(self._corners) - 1)
        P[sl, :] = 0.0
        P[:, sl] = 0.0
        P[sl, sl] = np.eye(2) * CORNER_RESEED_SIGMA_M**2
        self._ekf.set_state(self._ekf.x.copy(), P)

    # --- outputs ------------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        x = self._ekf.x
        return (float(x[0]), float(x[1]), float(x[2]))

    @property
    def cov(self) -> np.ndarray:
        """The pose's 3x3 covariance (the biases and a wrap corner in the state are left out)."""
        return self._ekf.P[POSE, POSE].copy()

    @property
    def sigma_xy(self) -> float:
        return math.sqrt(max(float(np.linalg.eigvalsh(self._ekf.P[:2, :2])[-1]), 0.0))

    @property
    def bias(self) -> tuple[om.Bias, np.ndarray]:
        """The odometry biases (s, β, δ) as estimated (odometry_model) and their 3x3 covariance."""
        s, beta, delta = self._ekf.x[BIAS]
        return (float(s), float(beta), float(delta)), self._ekf.P[BIAS, BIAS].copy()

    @property
    def odometry_only_pose(self) -> tuple[float, float, float]:
        return (float(self._dr[0]), float(self._dr[1]), float(self._dr[2]))

    @property
    def health(self) -> Health:
        c = self._counts
        return Health(
            nis_last=self._nis_last,
            innovation_last=self._innovation_last,
            rejected_payout=c["rejected_payout"],
            rejected_bearing=c["rejected_bearing"],
            accepted_payout=c["accepted_payout"],
            accepted_bearing=c["accepted_bearing"],
            consecutive_rejected_payout=self._consecutive_rejected_payout,
            corner_reseeds=self.corner_reseeds,
            pose=self.pose,
            cov=self.cov,
        )

    def nees(self, truth: Sequence[float], dims: str = "xy") -> float:
        return nees(self.pose, self._ekf.P[POSE, POSE], truth, dims)

    def reset(
        self, pose: Sequence[float], cov: np.ndarray | None = None, *, odometry_too: bool = True
    ) -> None:
        """Re-seat the pose (e.g. docked at S); the encoder reference and the biases are kept (they
        belong to the robot, not to where it is), their correlation with the old pose is not."""
        x_old, P_old = self._forget_corners()  # they re-enter on use
        x = x_old.copy()
        x[POSE] = (float(pose[0]), float(pose[1]), om.wrap_angle(float(pose[2])))
        P = np.zeros((N_STATE, N_STATE))
        P[POSE, POSE] = np.diag([1e-4, 1e-4, 4e-4]) if cov is None else np.asarray(cov, dtype=float)
        P[BIAS, BIAS] = P_old[BIAS, BIAS]
        self._ekf.set_state(x, P)
        if odometry_too:
            self._dr = (x[0], x[1], x[2])
        self._consecutive_rejected_payout = 0


def _projection_step(P: np.ndarray, H: np.ndarray, change: float) -> np.ndarray | None:
    """The state step that changes H·x by `change` as a perfect measurement of H·x would (the
    estimate projection of constrained Kalman filtering): P Hᵀ (H P Hᵀ)⁻¹ change. None if H·x
    has no variance to move."""
    s = float(H @ P @ H)
    return None if s <= 0.0 else (P @ H) / s * change


def payout_model(x: np.ndarray, corners: Sequence[Point]) -> tuple[float, np.ndarray | None]:
    """h(x) = fixed length over the corners + |p - c_last|, and H (None if too close to c_last)."""
    fixed = 0.0
    for (ax, ay), (bx, by) in zip(corners, corners[1:], strict=False):
        fixed += math.hypot(bx - ax, by - ay)
    cx, cy = corners[-1]
    dx, dy = x[0] - cx, x[1] - cy
    r = math.hypot(dx, dy)
    if r < MIN_RANGE_M:
        return fixed + r, None
    return fixed + r, np.array([dx / r, dy / r, 0.0])


def bearing_model(x: np.ndarray, last_corner: Point) -> tuple[float, np.ndarray | None]:
    """h(x) = wrap(atan2(cy - y, cx - x) - θ), and H (None if too close to the corner)."""
    dx, dy = last_corner[0] - x[0], last_corner[1] - x[1]
    r2 = dx * dx + dy * dy
    if r2 < MIN_RANGE_M**2:
        return math.nan, None
    h = om.wrap_angle(math.atan2(dy, dx) - x[2])
    return h, np.array([dy / r2, -dx / r2, -1.0])


def _isotropic(sigma_m: float) -> CornerPrior:
    def prior(a: Point) -> tuple[np.ndarray, np.ndarray]:
        return np.array([float(a[0]), float(a[1])]), np.eye(2) * sigma_m**2

    return prior


def _corner_key(p: Point) -> tuple[float, float]:
    return (round(float(p[0]), CORNER_KEY_DIGITS), round(float(p[1]), CORNER_KEY_DIGITS))


def _unit(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """Unit vector from b to a (zero when they coincide)."""
    dx, dy = float(a[0]) - float(b[0]), float(a[1]) - float(b[1])
    n = math.hypot(dx, dy)
    return np.array([dx / n, dy / n]) if n > 1e-12 else np.zeros(2)
