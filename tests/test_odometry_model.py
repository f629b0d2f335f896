"""Motion model: hand-computed lines and arcs, Jacobians against finite differences, noise growth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tc_robot.core import odometry_model as om

MPC = math.pi * 0.072 / 508.8
P2 = om.OdometryParams("encoders", MPC, 0.235, 0.235)


def test_wrap_angle_range():
    assert om.wrap_angle(math.pi) == math.pi
    assert om.wrap_angle(-math.pi) == math.pi
    assert om.wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert om.wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


def test_straight_line_from_counts():
    inc = om.increment_from_counts(1000, 1000, P2)
    assert inc.ds == pytest.approx(1000 * MPC)
    assert inc.dtheta == 0.0
    x, y, th = om.arc_step((1.0, 2.0, math.pi / 2), inc)
    assert (x, y, th) == pytest.approx((1.0, 2.0 + 1000 * MPC, math.pi / 2), abs=1e-12)


def test_spin_in_place():
    # Left back, right forward by the same amount: pure CCW rotation by 2 d / b.
    inc = om.increment_from_counts(-200, 200, P2)
    assert inc.ds == pytest.approx(0.0)
    assert inc.dtheta == pytest.approx(2 * 200 * MPC / 0.235)
    x, y, _ = om.arc_step((0.3, -0.4, 0.1), inc)
    assert (x, y) == pytest.approx((0.3, -0.4), abs=1e-15)


def test_quarter_circle_arc_hand_computed():
    # Radius 1 m quarter circle CCW from the origin heading +x ends at (1, 1) heading +y.
    inc = om.Increment(math.pi / 2, math.pi / 2)
    assert om.arc_step((0.0, 0.0, 0.0), inc) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-12)
    # Wheel form: b = 0.235, R = 1 → dl = (R - b/2) θ, dr = (R + b/2) θ.
    th = math.pi / 2
    dl, dr = (1 - 0.1175) * th / MPC, (1 + 0.1175) * th / MPC
    inc2 = om.increment_from_counts(dl, dr, P2)  # fractional counts are fine for the maths
    assert om.arc_step((0.0, 0.0, 0.0), inc2) == pytest.approx((1.0, 1.0, th), abs=1e-12)


def test_arc_matches_fine_euler_integration():
    inc = om.Increment(0.8, -1.3)
    pose = (0.2, 0.1, 2.9)
    n = 20000
    p = pose
    for _ in range(n):
        x, y, th = p
        d = inc.ds / n
        p = (
            x + d * math.cos(th + inc.dtheta / n / 2),
            y + d * math.sin(th + inc.dtheta / n / 2),
            th + inc.dtheta / n,
        )
    exact = om.arc_step(pose, inc)
    assert exact[:2] == pytest.approx(p[:2], abs=1e-9)
    assert exact[2] == pytest.approx(om.wrap_angle(p[2]), abs=1e-9)


def test_scales_and_wheel_base_enter_as_documented():
    p = om.OdometryParams("encoders", MPC, 0.25, 0.235, scale_left=1.02, scale_right=0.98)
    inc = om.increment_from_counts(100, 300, p)
    dl, dr = 1.02 * 100 * MPC, 0.98 * 300 * MPC
    assert inc.ds == pytest.approx((dl + dr) / 2)
    assert inc.dtheta == pytest.approx((dr - dl) / 0.25)


def test_distance_angle_increment_rescales_firmware_wheel_base():
    p = om.OdometryParams("distance_angle", 0.0, 0.26, 0.258, scale_left=1.01, scale_right=1.03)
    inc = om.increment_from_distance_angle(10.0, math.radians(2.0), p)
    assert inc.ds == pytest.approx(1.02 * 0.010)
    assert inc.dtheta == pytest.approx(1.02 * math.radians(2.0) * 0.258 / 0.26)


def _fd_jacobian(fun, x0, eps=1e-7):
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(fun(x0))
    J = np.zeros((len(f0), len(x0)))
    for i in range(len(x0)):
        dx = np.zeros_like(x0)
        dx[i] = eps
        d = (np.asarray(fun(x0 + dx)) - np.asarray(fun(x0 - dx))) / (2 * eps)
        J[:, i] = d
    return J


@pytest.mark.parametrize("ds,dth", [(0.3, 0.7), (0.01, 1e-6), (0.0, 0.4), (-0.2, -2.5), (0.05, 0.0)])
def test_jacobians_against_finite_differences(ds, dth):
    pose = (0.4, -1.1, 3.0)
    inc = om.Increment(ds, dth)

    def f_state(v):
        out = om.arc_step((v[0], v[1], v[2]), inc)
        return [out[0], out[1], pose[2] + dth + (v[2] - pose[2])]  # unwrapped heading

    def f_inc(v):
        out = om.arc_step(pose, om.Increment(v[0], v[1]))
        return [out[0], out[1], pose[2] + v[1]]

    np.testing.assert_allclose(om.jacobian_state(pose, inc), _fd_jacobian(f_state, pose), atol=1e-7)
    np.testing.assert_allclose(om.jacobian_increment(pose, inc), _fd_jacobian(f_inc, [ds, dth]), atol=1e-6)


def test_noise_grows_with_motion_not_time():
    assert not om.process_noise((0, 0, 0), om.Increment(0.0, 0.0), P2).any()
    q1 = om.process_noise((0, 0, 0), om.Increment(0.1, 0.0), P2)
    q2 = om.process_noise((0, 0, 0), om.Increment(0.2, 0.0), P2)
    assert q2[0, 0] == pytest.approx(2 * q1[0, 0])
    assert q1[2, 2] == pytest.approx(P2.k_slip * 0.1)
    spin = om.process_noise((0, 0, 0), om.Increment(0.0, 1.0), P2)
    assert spin[2, 2] == pytest.approx(P2.k_rot)
    assert spin[0, 0] == pytest.approx(0.0)
    assert np.allclose(q1, q1.T)


def test_predict_terms_is_bit_identical_to_the_separate_functions():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        pose = (float(rng.normal()), float(rng.normal()), float(rng.uniform(-math.pi, math.pi)))
        scale = 10.0 ** rng.integers(-7, 0)  # tiny turns take the series branch of the chord
        inc = om.Increment(float(rng.normal()) * 0.05, float(rng.normal()) * scale)
        moved, F, Q = om.predict_terms(pose, inc, P2)
        assert moved == om.arc_step(pose, inc)
        assert np.array_equal(F, om.jacobian_state(pose, inc))
        assert np.array_equal(Q, om.process_noise(pose, inc, P2))


BIASES = [(0.0, 0.0, 0.0), (0.012, -0.008, 0.003), (-0.02, 0.015, -0.004)]


@pytest.mark.parametrize("bias", BIASES)
@pytest.mark.parametrize("ds,dth", [(0.3, 0.7), (0.01, 1e-6), (0.0, 0.4), (-0.2, -2.5), (0.05, 0.0)])
def test_biased_prediction_jacobians_against_finite_differences(ds, dth, bias):
    pose = (0.4, -1.1, 3.0)
    inc = om.Increment(ds, dth)
    moved, F_all, Q = om.predict_terms_biased(pose, bias, inc, P2)
    F, F_bias = F_all[:, :3], F_all[:, 3:]

    def unwrapped(p, b):
        out = om.arc_step(p, om.biased_increment(inc, b, P2.wheel_base_m)[0])
        turn = om.biased_increment(inc, b, P2.wheel_base_m)[0].dtheta
        return [out[0], out[1], p[2] + turn]

    def f_state(v):
        return unwrapped((v[0], v[1], v[2]), bias)

    def f_bias(v):
        return unwrapped(pose, (v[0], v[1], v[2]))

    biased, J = om.biased_increment(inc, bias, P2.wheel_base_m)
    assert moved == pytest.approx(om.arc_step(pose, biased), abs=1e-15)
    G = om.jacobian_increment(pose, biased)
    np.testing.assert_allclose(F_bias, G @ J, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(F, _fd_jacobian(f_state, pose), atol=1e-7)
    np.testing.assert_allclose(F_bias, _fd_jacobian(f_bias, bias), atol=1e-6)
    # The noise is the measured increment's slip, carried by the biased step's G.
    G = om.jacobian_increment(pose, om.biased_increment(inc, bias, P2.wheel_base_m)[0])
    vds, vdth = om.increment_noise(inc, P2)
    np.testing.assert_allclose(Q, G @ np.diag([vds, vdth]) @ G.T, rtol=1e-12, atol=1e-18)
    if bias == (0.0, 0.0, 0.0):  # no bias: the unbiased prediction
        moved0, F0, Q0 = om.predict_terms(pose, inc, P2)
        assert moved == moved0 and np.array_equal(F, F0)
        np.testing.assert_allclose(Q, Q0, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("bias", BIASES)
def test_bias_increment_jacobian_against_finite_differences(bias):
    inc = om.Increment(0.04, -0.3)

    def f(v):
        out = om.biased_increment(inc, (v[0], v[1], v[2]), 0.235)[0]
        return [out.ds, out.dtheta]

    J = om.biased_increment(inc, bias, 0.235)[1]
    np.testing.assert_allclose(J, _fd_jacobian(f, bias), atol=1e-8)


def test_biases_are_the_wheels_scale_base_and_difference():
    # The biased increment is what the wheels make with scales 1 + s ∓ δ/2 and base b (1 + β).
    s, beta, delta = 0.01, -0.02, 0.004
    true = om.OdometryParams(
        "encoders",
        MPC,
        0.235 * (1 + beta),
        0.235,
        scale_left=1 + s - delta / 2,
        scale_right=1 + s + delta / 2,
    )
    for counts in [(100, 300), (-200, 200), (500, 500), (40, -10)]:
        want = om.increment_from_counts(*counts, true)
        got = om.biased_increment(om.increment_from_counts(*counts, P2), (s, beta, delta), 0.235)[0]
        assert (got.ds, got.dtheta) == pytest.approx((want.ds, want.dtheta), abs=1e-15)
    # Distance/angle (Create 1): the same map of what the firmware reports.
    p1 = om.OdometryParams("distance_angle", 0.0, 0.235, 0.258)
    dl, dr = 0.010, 0.016  # wheel travels in one frame, as the firmware counted them
    dist_mm, angle = 1000 * (dl + dr) / 2, (dr - dl) / 0.258
    got = om.biased_increment(om.increment_from_distance_angle(dist_mm, angle, p1), (s, beta, delta), 0.235)[
        0
    ]
    tl, tr = (1 + s - delta / 2) * dl, (1 + s + delta / 2) * dr
    assert (got.ds, got.dtheta) == pytest.approx(((tl + tr) / 2, (tr - tl) / (0.235 * (1 + beta))), abs=1e-15)
