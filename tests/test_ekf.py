"""Localizer: encoder wrap, measurement models and Jacobians, gating of a snagged cable, consistency,
and a golden numeric run that pins filterpy's behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tc_robot.core import odometry_model as om
from tc_robot.core.calibration import Calibration
from tc_robot.core.ekf import (
    BEARING_MAX_SIGMA_RAD,
    BIAS,
    CORNER_RELEARN_M,
    N_STATE,
    Localizer,
    bearing_model,
    corner_slice,
    payout_model,
)
from tc_robot.core.profiles import load_profile

PROFILE = load_profile("create2")
MPC = PROFILE.metres_per_count
CAL = Calibration(sigma_payout_m=0.02, sigma_bearing_rad=0.05, k_dist=1e-4, k_rot=1e-3, k_slip=1e-4)


def enc(left: int, right: int) -> dict[int, int]:
    # Packets 43/44 are signed 16-bit on the wire (C2-OI); keep the values in that range.
    def s16(v: int) -> int:
        return ((v + 32768) & 0xFFFF) - 32768

    return {43: s16(left), 44: s16(right)}


def test_first_frame_only_sets_the_reference():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    loc.on_odometry(enc(12345, -2000), 0.0)
    assert loc.pose == (0.0, 0.0, 0.0)
    loc.on_odometry(enc(12345 + 100, -2000 + 100), 0.015)
    assert loc.pose[0] == pytest.approx(100 * MPC)


@pytest.mark.parametrize("start,step", [(32760, 20), (-32760, -20), (65530, 12), (5, -12)])
def test_encoder_wrap_both_directions(start, step):
    loc = Localizer(PROFILE, CAL, (1.0, 1.0))
    loc.on_odometry(enc(start, start), 0.0)
    loc.on_odometry(enc(start + step, start + step), 0.015)
    assert loc.pose[0] == pytest.approx(1.0 + step * MPC, abs=1e-12)
    assert loc.odometry_only_pose[0] == pytest.approx(1.0 + step * MPC, abs=1e-12)


def test_parked_robot_covariance_does_not_grow():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    for i in range(500):
        loc.on_odometry(enc(777, 777), i * 0.015)
    np.testing.assert_array_equal(loc.cov, np.diag([1e-4, 1e-4, 4e-4]))


def _fd(fun, x0, eps=1e-7):
    x0 = np.asarray(x0, dtype=float)
    return np.array([(fun(x0 + e) - fun(x0 - e)) / (2 * eps) for e in np.eye(len(x0)) * eps])


def test_payout_model_and_jacobian():
    corners = [(0.0, 0.0), (2.0, 0.0), (2.0, 1.5)]
    x = np.array([3.0, 3.0, 0.4])
    h, H = payout_model(x, corners)
    assert h == pytest.approx(2.0 + 1.5 + math.hypot(1.0, 1.5))
    np.testing.assert_allclose(H, _fd(lambda v: payout_model(v, corners)[0], x), atol=1e-7)


@pytest.mark.parametrize("theta", [0.3, math.pi - 1e-3, -math.pi + 1e-3])
def test_bearing_model_and_jacobian(theta):
    c = (0.5, -1.0)
    x = np.array([1.5, 0.2, theta])
    h, H = bearing_model(x, c)
    assert h == pytest.approx(om.wrap_angle(math.atan2(-1.2, -1.0) - theta))
    # Differentiate the unwrapped angle (the wrap is a constant offset locally).
    fd = _fd(lambda v: math.atan2(c[1] - v[1], c[0] - v[0]) - v[2], x)
    np.testing.assert_allclose(H, fd, atol=1e-7)


def _drive_out(loc: Localizer, counts: int, steps: int = 50) -> None:
    loc.on_odometry(enc(0, 0), 0.0)
    for i in range(1, steps + 1):
        loc.on_odometry(enc(i * counts // steps, i * counts // steps), i * 0.015)


def test_payout_update_pulls_range_and_shrinks_variance():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    _drive_out(loc, 4000)  # about 1.78 m along +x
    x_before, var_before = loc.pose[0], loc.cov[0, 0]
    res = loc.on_payout(x_before + 0.03, [(0.0, 0.0)], 1.0)
    assert res.accepted and res.innovation == pytest.approx(0.03)
    assert x_before < loc.pose[0] < x_before + 0.03
    assert loc.cov[0, 0] < var_before
    assert loc.health.accepted_payout == 1


def test_snagged_cable_is_rejected_and_counted():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    _drive_out(loc, 4000)
    pose, cov = loc.pose, loc.cov
    # A snag on an unknown obstacle: payout 0.6 m longer than the straight cable (many sigmas).
    res = loc.on_payout(pose[0] + 0.6, [(0.0, 0.0)], 1.0)
    assert not res.accepted and res.reason == "gated"
    assert res.nis > CAL.gate_sigmas**2
    assert loc.pose == pose
    np.testing.assert_array_equal(loc.cov, cov)
    h = loc.health
    assert (h.rejected_payout, h.accepted_payout, h.consecutive_rejected_payout) == (1, 0, 1)


def test_bearing_residual_wrapped_before_gating():
    # Heading near +π, measurement near -π: the raw difference is ~2π but the true residual is tiny.
    loc = Localizer(PROFILE, CAL, (0.0, 0.0), theta0=math.pi - 0.01)
    _drive_out(loc, -4000)  # reverse: ends at about (+1.78, 0) facing -x... heading stays near π
    x, y, th = loc.pose
    h, _ = bearing_model(np.array([x, y, th]), (0.0, 0.0))
    z = om.wrap_angle(h + 0.02)
    res = loc.on_bearing(z, (0.0, 0.0), 1.0)
    assert res.accepted
    assert res.innovation == pytest.approx(0.02, abs=1e-9)
    assert -math.pi < loc.pose[2] <= math.pi


def test_degenerate_and_disabled_updates_are_skipped_not_counted():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0), use_bearing=False)
    assert loc.on_payout(0.0, [(0.0, 0.0)], 0.0).reason == "degenerate"
    assert loc.on_bearing(0.0, (5.0, 0.0), 0.0).reason == "disabled"
    h = loc.health
    assert h.rejected_payout == h.accepted_payout == h.rejected_bearing == 0


def test_consistent_on_random_runs():
    """Seeded Monte Carlo of the filter's own model: average NEES ≈ 2 for xy, ≈ 3 for the biases,
    the true biases drawn from their priors and fixed for the run, the slip random."""
    rng = np.random.default_rng(7)
    cal = CAL
    nees, nees_bias = [], []
    for _ in range(40):
        loc = Localizer(PROFILE, cal, (0.0, 0.0), sigma_xy0=1e-3, sigma_theta0=1e-3)
        params = loc.params
        sigmas = [cal.sigma_wheel_scale, cal.sigma_wheel_base, cal.sigma_wheel_diff]
        bias = tuple(float(v) for v in rng.normal(0.0, sigmas))
        truth = (0.0, 0.0, 0.0)
        for k in range(300):
            ds, dth = 0.01, 0.01 * math.sin(k / 30.0) + (0.05 if k % 100 > 80 else 0.0)
            inc = om.Increment(ds, dth)
            vds, vdth = om.increment_noise(inc, params)
            slipped = om.Increment(ds + rng.normal(0, math.sqrt(vds)), dth + rng.normal(0, math.sqrt(vdth)))
            truth = om.arc_step(truth, om.biased_increment(slipped, bias, params.wheel_base_m)[0])
            loc.predict(inc)
            if k % 5 == 4:
                r = math.hypot(truth[0], truth[1])
                loc.on_payout(r + rng.normal(0, cal.sigma_payout_m), [(0.0, 0.0)], k)
        nees.append(loc.nees(truth))
        b, P = loc.bias
        e = np.array(b) - bias
        nees_bias.append(float(e @ np.linalg.solve(P, e)))
    assert 1.2 < float(np.mean(nees)) < 3.0
    assert 1.8 < float(np.mean(nees_bias)) < 4.2


def test_a_wheel_base_error_is_learnt_from_the_payout():
    # The true wheel base is 1.5 % longer than calibrated (every turn 1.5 % short): the payout
    # alone, from S, over a drive of legs and turns, teaches the filter the bias, while dead
    # reckoning keeps the error.
    rng = np.random.default_rng(3)
    cal = Calibration(sigma_payout_m=0.003, k_dist=1e-6, k_rot=1e-5, k_slip=4e-5)
    loc = Localizer(PROFILE, cal, (0.0, 0.0), use_bearing=False, sigma_xy0=1e-3, sigma_theta0=1e-3)
    true_bias = (0.0, 0.015, 0.0)
    truth = (0.0, 0.0, 0.0)
    (_, P0) = loc.bias
    steps = []
    for leg in range(12):
        steps += [om.Increment(0.01, 0.0)] * (60 + 15 * (leg % 3))  # 0.6-0.9 m straight
        steps += [om.Increment(0.0, 0.04 * (1 if leg % 4 else -1))] * 40  # a 92 degree turn
    for k, inc in enumerate(steps):
        truth = om.arc_step(truth, om.biased_increment(inc, true_bias, loc.params.wheel_base_m)[0])
        loc.predict(inc)
        if k % 3 == 0:
            loc.on_payout(math.hypot(truth[0], truth[1]) + rng.normal(0, 0.002), [(0.0, 0.0)], k)
    (s, beta, delta), P = loc.bias
    assert beta == pytest.approx(true_bias[1], abs=0.002)
    assert math.sqrt(P[1, 1]) < 0.5 * math.sqrt(P0[1, 1])
    assert math.hypot(loc.pose[0] - truth[0], loc.pose[1] - truth[1]) < 0.01
    dr = loc.odometry_only_pose
    assert math.hypot(dr[0] - truth[0], dr[1] - truth[1]) > 0.05  # dead reckoning is pure odometry


def test_create1_distance_angle_frames_use_the_biases():
    # Create 1 reports distance and angle per frame: the biases scale those (and the estimate is
    # the biased one), dead reckoning takes them as they are.
    create1 = load_profile("create1")
    loc = Localizer(create1, CAL, (0.0, 0.0))
    loc._ekf.x[BIAS] = (0.02, 0.0, 0.0)  # as if learnt: wheels 2 % long
    frame = {19: 100, 20: 0}  # 100 mm straight ahead
    loc.on_odometry(frame, 0.015)
    assert loc.pose[0] == pytest.approx(1.02 * loc.odometry_only_pose[0])
    assert loc.odometry_only_pose[0] == pytest.approx(0.1)  # scales 1 in CAL
    # The pose covariance picks up the bias uncertainty (and stays the pose's 3x3).
    assert loc.cov.shape == (3, 3) and loc.cov[0, 0] > 1e-4


def _golden_run() -> Localizer:
    """Fixed inputs: encoder counts crossing the wrap, payouts and bearings from a truth path whose
    right wheel is 1% long (so the filter has work to do), one snag."""
    rng = np.random.default_rng(12345)
    base = (0.5, -0.25)
    loc = Localizer(PROFILE, CAL, base, theta0=0.3)
    truth = (base[0], base[1], 0.3)
    true_params = om.OdometryParams("encoders", MPC, 0.235, 0.235, scale_right=1.01)
    left = right = 32700  # the run crosses the 16-bit wrap
    loc.on_odometry(enc(left, right), 0.0)
    for k in range(1, 400):
        dl, dr = int(rng.integers(15, 40)), int(rng.integers(15, 40))
        left, right = left + dl, right + dr
        truth = om.arc_step(truth, om.increment_from_counts(dl, dr, true_params))
        loc.on_odometry(enc(left, right), k * 0.015)
        r = math.hypot(truth[0] - base[0], truth[1] - base[1])
        if k % 7 == 0:
            snag = 0.5 if k == 350 else 0.0
            loc.on_payout(r + snag + rng.normal(0, 0.02), [base], k * 0.015)
        if k % 11 == 0:
            h = math.atan2(base[1] - truth[1], base[0] - truth[0]) - truth[2]
            loc.on_bearing(om.wrap_angle(h + rng.normal(0, 0.05)), base, k * 0.015)
    return loc


# Pinned outputs of _golden_run (filterpy 2.0.0, numpy 2). A change here means the Kalman algebra
# changed: find out why before re-pinning. (Re-pinned when the odometry biases joined the state:
# the 1 % long right wheel is now partly learnt, s ≈ 0.003 and δ ≈ 0.002 of the true 0.005, 0.01.)
GOLDEN_POSE = (5.196908074274699, 0.35808992110406734, 0.2559330913275772)
GOLDEN_COV = [
    [0.0004518621412903566, -0.003064630577397107, -0.000718570465381057],
    [-0.003064630577397107, 0.024106065849945273, 0.005510847636997105],
    [-0.000718570465381057, 0.005510847636997105, 0.0018224471866229034],
]
GOLDEN_BIAS = (0.0027613872296388424, 0.00019042477624836628, 0.0018645708802447162)
GOLDEN_COUNTS = (56, 1, 36, 0)


def test_golden_numeric_run():
    loc = _golden_run()
    h = loc.health
    assert (h.accepted_payout, h.rejected_payout, h.accepted_bearing, h.rejected_bearing) == GOLDEN_COUNTS
    np.testing.assert_allclose(loc.pose, GOLDEN_POSE, rtol=0, atol=1e-10)
    np.testing.assert_allclose(loc.cov, GOLDEN_COV, rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(loc.bias[0], GOLDEN_BIAS, rtol=0, atol=1e-12)


def _wrapped_run(
    track: bool,
    true_corner: tuple[float, float] = (0.93, 0.95),
    prior_sigma: float = 0.10,
    steps: int = 900,
) -> tuple[Localizer, tuple[float, float, float], tuple[float, float], float]:
    """The cable from S wraps an obstacle whose real corner is off the cell corner (1, 1) the map
    knows (by 9 cm by default); the robot drives an arc round it. Payout and bearing come from the
    real corner. Returns the localizer, the true pose, the true corner and the worst position error."""
    rng = np.random.default_rng(7)
    base, cell_corner = (0.0, 0.0), (1.0, 1.0)
    # The odometry here is exact and the calibration says so (no biases to learn): this is about
    # the corner. (Circling 0.2 m past a free corner with 1% bias priors, the EKF drifts: the
    # corner's walk and a wrong wheel scale explain the readings together.)
    cal = Calibration(
        sigma_payout_m=0.004,
        sigma_bearing_rad=0.012,
        k_dist=1e-4,
        k_rot=2e-4,
        k_slip=1e-4,
        sigma_wheel_scale=0.0,
        sigma_wheel_base=0.0,
        sigma_wheel_diff=0.0,
    )
    truth = (1.3, 0.6, math.pi / 2)
    loc = Localizer(PROFILE, cal, truth[:2], theta0=truth[2], sigma_xy0=0.003, sigma_theta0=0.005)
    params = om.OdometryParams("encoders", MPC, 0.235, 0.235)
    left = right = 0
    loc.on_odometry(enc(left, right), 0.0)
    prefix = math.hypot(*true_corner)
    worst = 0.0
    for k in range(1, steps):
        dl, dr = 18, 26  # a left-turning arc round the corner
        left, right = left + dl, right + dr
        truth = om.arc_step(truth, om.increment_from_counts(dl, dr, params))
        loc.on_odometry(enc(left, right), k * 0.015)
        dx, dy = true_corner[0] - truth[0], true_corner[1] - truth[1]
        payout = prefix + math.hypot(dx, dy) + rng.normal(0, 0.002)
        bearing = om.wrap_angle(math.atan2(dy, dx) - truth[2] + rng.normal(0, math.radians(0.5)))
        corners = [base, cell_corner]
        extra = 0.0
        if track:
            corners, extra = loc.track_corners(corners, prior_sigma)
        loc.on_payout(payout, corners, k * 0.015, extra_var=extra)
        loc.on_bearing(bearing, corners[-1], k * 0.015)
        worst = max(worst, math.hypot(loc.pose[0] - truth[0], loc.pose[1] - truth[1]))
    return loc, truth, true_corner, worst


def test_a_wrap_corner_off_its_cell_corner_is_estimated_with_the_pose():
    loc, truth, true_corner, _ = _wrapped_run(track=True)
    (cx, cy), P = loc.corner_estimate
    assert math.hypot(cx - true_corner[0], cy - true_corner[1]) < 0.02
    assert math.hypot(loc.pose[0] - truth[0], loc.pose[1] - truth[1]) < 0.02
    assert P.shape == (2, 2) and loc.cov.shape == (3, 3)
    # With the cell corner taken as exact, the same readings pull the estimate well off.
    fixed, truth2, _, _ = _wrapped_run(track=False)
    assert math.hypot(fixed.pose[0] - truth2[0], fixed.pose[1] - truth2[1]) > 0.05


def test_a_corner_keeps_what_it_learnt_while_the_cable_holds_it_and_after_it_lets_go():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    loc.on_odometry(enc(0, 0), 0.0)
    loc.on_odometry(enc(4000, 4000), 0.015)  # 2 m out along x
    a, b = (1.0, 0.2), (1.6, -0.3)
    pts, _ = loc.track_corners([(0.0, 0.0), a], 0.1)
    assert loc.corner_estimate is not None and pts[-1] == a
    loc._ekf.x[corner_slice(0).start] = 1.05  # as if measurements had moved it
    loc._ekf.P[0, corner_slice(0).start] = loc._ekf.P[corner_slice(0).start, 0] = 1e-5  # and tied to x
    # The cable wraps a second corner: the first stays in the state with its estimate and its
    # correlation with the pose (so it adds no payout variance of its own)...
    pts, var = loc.track_corners([(0.0, 0.0), a, b], 0.1)
    assert pts[1] == pytest.approx((1.05, 0.2)) and pts[2] == b and var == 0.0
    assert len(loc._ekf.x) == N_STATE + 4 and loc._ekf.P[0, corner_slice(0).start] == 1e-5
    # ... and is the state's corner again, as it was, when the cable unwraps from the second.
    pts, _ = loc.track_corners([(0.0, 0.0), a], 0.1)
    assert pts[-1] == pytest.approx((1.05, 0.2))
    (_, cov_held) = loc.corner_estimate
    # Let go of entirely, it leaves the state; the next wrap starts from what it learnt, a
    # little less sure of it, not from the cell corner.
    pts, _ = loc.track_corners([(0.0, 0.0)], 0.1)
    assert loc.corner_estimate is None and len(loc._ekf.x) == N_STATE
    pts, _ = loc.track_corners([(0.0, 0.0), a], 0.1)
    assert pts[-1] == pytest.approx((1.05, 0.2))
    (_, cov_again) = loc.corner_estimate
    assert np.diag(cov_again) == pytest.approx(np.diag(cov_held) + CORNER_RELEARN_M**2)


def test_a_prior_function_places_a_new_corner_and_its_covariance():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    a = (1.0, 0.2)
    prior = np.diag([0.04**2, 0.1**2])
    pts, _ = loc.track_corners([(0.0, 0.0), a], lambda q: (np.array([q[0] - 0.1, q[1]]), prior))
    assert pts[-1] == pytest.approx((0.9, 0.2))
    assert loc.corner_estimate[1] == pytest.approx(prior)


def test_a_bearing_too_wide_for_its_linearisation_is_not_fused():
    # Just past a corner known to 10 cm, the angle to it spans more than the tangent of atan2
    # can stand for: the reading is skipped (and says why), not fused into a jump.
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    loc.track_corners([(-1.0, 0.0), (-0.3, 0.0)], 0.1)
    x0 = loc._ekf.x.copy()
    res = loc.on_bearing(math.pi - 0.3, (-0.3, 0.0), 1.0)
    assert not res.accepted and res.reason == "nonlinear" and res.sigma > BEARING_MAX_SIGMA_RAD
    assert np.array_equal(loc._ekf.x, x0)
    # Far from the same corner the same uncertainty is a small angle: fused.
    far = Localizer(PROFILE, CAL, (2.0, 0.0))
    far.track_corners([(-1.0, 0.0), (-0.3, 0.0)], 0.1)
    assert far.on_bearing(math.pi, (-0.3, 0.0), 1.0).accepted


@pytest.mark.parametrize("really_wrapped", [True, False])
def test_wrap_nis_tells_a_cable_that_has_reached_its_corner_from_one_that_has_not(really_wrapped):
    # The model has just wrapped the cell corner (1, 1); the real obstacle is smaller, so the
    # real cable may still run straight from S. The readings say which.
    base, corner = (0.0, 0.0), (1.0, 1.0)
    loc = Localizer(PROFILE, CAL, (1.6, 1.3), theta0=0.0, sigma_xy0=0.005, sigma_theta0=0.01)
    pts, var = loc.track_corners([base, corner], 0.05)
    p = (1.6, 1.3)
    anchor = corner if really_wrapped else base
    payout = (math.hypot(*corner) if really_wrapped else 0.0) + math.hypot(p[0] - anchor[0], p[1] - anchor[1])
    bearing = math.atan2(anchor[1] - p[1], anchor[0] - p[0])
    wrapped, straight = loc.wrap_nis(payout, bearing, pts, var)
    assert (wrapped < straight) == really_wrapped


def test_a_corner_whose_readings_keep_failing_the_gate_is_reseeded_not_the_pose():
    # The state's corner is held tight (1 cm) where the real cable does not wrap (the model
    # wrapped a different corner of the real obstacle, 30 cm away): the readings are gated out
    # one after another. After a few, the corner is re-seeded wide and the readings move it to
    # the real corner, while the pose stays where odometry and the earlier fixes put it.
    loc, truth, true_corner, worst = _wrapped_run(True, true_corner=(0.75, 0.8), prior_sigma=0.01, steps=600)
    assert loc.corner_reseeds >= 1
    (cx, cy), _ = loc.corner_estimate
    assert math.hypot(cx - true_corner[0], cy - true_corner[1]) < 0.03
    assert math.hypot(loc.pose[0] - truth[0], loc.pose[1] - truth[1]) < 0.04
    assert worst < 0.05  # held tight to the wrong corner instead, the pose strays 7 cm


def test_every_corner_of_the_cable_is_in_the_state_with_its_payout_jacobian():
    # Wrapped twice: both corners are estimated, and the payout's H on each is ∂h/∂c.
    loc = Localizer(PROFILE, CAL, (2.5, 1.0))
    cable = [(0.0, 0.0), (1.0, 0.2), (1.6, 0.9)]
    pts, var = loc.track_corners(cable, 0.05)
    assert var == 0.0 and len(loc._ekf.x) == N_STATE + 4
    _, H, _ = loc._payout_terms(pts, 0.0, True)
    x = loc._ekf.x.copy()

    def h(v):
        c1, c2 = (
            (v[corner_slice(0)][0], v[corner_slice(0)][1]),
            (v[corner_slice(1)][0], v[corner_slice(1)][1]),
        )
        return payout_model(v, [cable[0], c1, c2])[0]

    np.testing.assert_allclose(H, _fd(h, x), atol=1e-7)
    # Taken as not yet wrapped at the last corner, the cable runs from the first: H there is
    # zero and the first corner carries the range.
    _, H2, _ = loc._payout_terms(pts[:-1], 0.0, False)
    assert not H2[corner_slice(1)].any()
    fd = _fd(lambda v: payout_model(v, [cable[0], (v[corner_slice(0)][0], v[corner_slice(0)][1])])[0], x)
    np.testing.assert_allclose(H2, fd, atol=1e-7)


def test_readings_through_a_corner_leave_the_biases_alone():
    loc = Localizer(PROFILE, CAL, (0.0, 0.0))
    _drive_out(loc, 4000)
    pts, _ = loc.track_corners([(0.0, 0.0), (1.0, 0.3)], 0.05)
    b0, Pb0 = loc.bias
    x, y = loc.pose[:2]
    assert loc.on_payout(math.hypot(1.0, 0.3) + math.hypot(x - 1.0, y - 0.3) + 0.01, pts, 1.0).accepted
    b1, Pb1 = loc.bias
    assert b1 == b0 and np.array_equal(Pb1, Pb0)
    # From S they are learnt.
    loc.track_corners([(0.0, 0.0)], 0.05)
    assert loc.on_payout(x + 0.01, [(0.0, 0.0)], 2.0).accepted
    assert loc.bias[0] != b0


def _tied_corner(tie: float) -> Localizer:
    """2 m out along x, with one corner in the state at (1.0, 0.2) whose x estimate is
    correlated with the pose's x by `tie` (as payout readings leave them)."""
    loc = Localizer(PROFILE, CAL, (2.0, 0.0))
    loc.track_corners([(0.0, 0.0), (1.0, 0.2)], 0.1)
    i = corner_slice(0).start
    P = loc._ekf.P.copy()
    P[0, i] = P[i, 0] = tie * math.sqrt(P[0, 0] * P[i, i])
    loc._ekf.set_state(loc._ekf.x, P)
    return loc


def test_a_corner_outside_where_it_can_be_is_held_there_and_the_pose_moves_with_it():
    loc = _tied_corner(0.5)
    i = corner_slice(0).start
    x0, P0 = loc._ekf.x.copy(), loc._ekf.P.copy()
    # Inside its box, or with no box: nothing moves.
    assert loc.keep_corners_within([(0.9, 0.1, 1.1, 0.3)]) == 0
    assert loc.keep_corners_within([None]) == 0
    assert np.array_equal(loc._ekf.x, x0)
    # 1 cm west of its box: the corner goes on the bound, and the pose with it by their
    # correlation (as a perfect reading of the corner's x would move it); the covariance stays.
    assert loc.keep_corners_within([(1.01, -math.inf, math.inf, math.inf)]) == 1
    x = loc._ekf.x
    assert x[i] == pytest.approx(1.01) and x[i + 1] == pytest.approx(0.2)
    assert x[0] - x0[0] == pytest.approx(P0[0, i] / P0[i, i] * 0.01) and x[0] > x0[0]
    assert np.array_equal(loc._ekf.P, P0)


def test_a_corner_held_far_from_where_a_reading_put_it_does_not_throw_the_pose():
    # 60 cm outside its box (a reading no pose explains put it there): moving the pose by the
    # correlation would be a jump of 5 of its sigmas. Only the corner moves.
    loc = _tied_corner(0.9)
    x0 = loc._ekf.x.copy()
    assert loc.keep_corners_within([(1.6, 0.1, 1.8, 0.3)]) == 1
    assert loc._ekf.x[corner_slice(0).start] == pytest.approx(1.6)
    assert np.array_equal(loc._ekf.x[:3], x0[:3])


def test_the_position_is_held_within_the_cable_length_of_s():
    # An estimate 0.4 m beyond the reach of a 1 m cable from S is put on the circle, along the
    # range; the heading and biases move only through their correlation with the position, and
    # the covariance stays. Within reach, nothing moves.
    loc = Localizer(PROFILE, CAL, (1.4, 0.0), sigma_xy0=0.05)
    P0 = loc._ekf.P.copy()
    assert loc.keep_within_reach((0.0, 0.0), 1.5) == 0.0
    moved = loc.keep_within_reach((0.0, 0.0), 1.0)
    assert moved == pytest.approx(0.4)
    assert loc.pose[:2] == pytest.approx((1.0, 0.0))
    assert np.array_equal(loc._ekf.P, P0)
    # Off the axis, with a covariance longer across the range than along it: the position
    # lands on the circle (to first order) and does not slide across it.
    loc.reset((0.0, 1.3, 0.0), np.diag([0.04, 0.0025, 1e-4]))
    loc.keep_within_reach((0.0, 0.0), 1.0)
    assert math.hypot(*loc.pose[:2]) == pytest.approx(1.0, abs=1e-9)
    assert loc.pose[0] == pytest.approx(0.0, abs=1e-12)
