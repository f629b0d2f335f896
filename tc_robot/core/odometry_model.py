"""Differential-drive motion model: increments, exact-arc prediction, Jacobians, motion noise.

Pure maths; the Localizer and the dead-reckoning integrator share it, and calibration fitting
reuses `increment_from_counts` / `arc_step`.

Increment (body frame) from wheel travels dl, dr (m), wheel base b:
    ds = (dl + dr) / 2          dθ = (dr - dl) / b
Encoders (Create 2):  dl = s_l · counts_l · m_per_count,  dr = s_r · counts_r · m_per_count.
Distance/angle (Create 1): ds = s̄ · distance_mm / 1000,  dθ = s̄ · angle_rad · b_firmware / b,
with s̄ = (s_l + s_r)/2 (the firmware already averaged the wheels with its own wheel base).

Prediction along a constant-curvature arc (exact, not Euler): the chord has length
c·ds with c = sinc(dθ/2) = sin(dθ/2)/(dθ/2), at heading φ = θ + dθ/2:
    x' = x + c ds cos φ      y' = y + c ds sin φ      θ' = wrap(θ + dθ)

Motion noise grows with distance and rotation, never with time spent parked:
    var(ds) = k_dist |ds|        var(dθ) = k_rot |dθ| + k_slip |ds|
    Q = G diag(var(ds), var(dθ)) Gᵀ,   G = ∂(x', y', θ')/∂(ds, dθ)

Odometry biases (what a calibration leaves: fixed for a run, so not noise). b = (s, β, δ): the
common wheel scale error s, the wheel base error β (true base = b (1 + β)) and the left/right
difference δ, all relative to the calibrated values: dl = (1 + s - δ/2) dl₀, dr = (1 + s + δ/2) dr₀.
In terms of the calibrated increment (ds₀, dθ₀), with dr₀ - dl₀ = b dθ₀:
    ds = (1 + s) ds₀ + δ b dθ₀ / 4          dθ = ((1 + s) dθ₀ + δ ds₀ / b) / (1 + β)
Distance/angle odometry (Create 1) is the same linear map of the wheel travels, so the same form
holds there: s scales the distance, (1 + s)/(1 + β) the angle, δ turns a straight line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Pose = tuple[float, float, float]


def wrap_angle(a: float) -> float:
    """Wrap to (-π, π]."""
    w = math.remainder(a, math.tau)  # in [-π, π]
    return math.pi if w == -math.pi else w


@dataclass(frozen=True, slots=True)
class OdometryParams:
    mode: str  # "encoders" | "distance_angle"
    metres_per_count: float
    wheel_base_m: float  # calibrated b
    firmware_wheel_base_m: float  # the profile's b (what the firmware divides by for packet 20)
    scale_left: float = 1.0
    scale_right: float = 1.0
    k_dist: float = 1e-4  # m² per metre travelled
    k_rot: float = 1e-3  # rad² per radian turned
    k_slip: float = 1e-4  # rad² per metre travelled (heading creep while driving straight)


@dataclass(frozen=True, slots=True)
class Increment:
    ds: float  # m, along the arc
    dtheta: float  # rad, CCW


def increment_from_counts(d_left: int, d_right: int, p: OdometryParams) -> Increment:
    dl = p.scale_left * d_left * p.metres_per_count
    dr = p.scale_right * d_right * p.metres_per_count
    return Increment(0.5 * (dl + dr), (dr - dl) / p.wheel_base_m)


def increment_from_distance_angle(distance_mm: float, angle_rad: float, p: OdometryParams) -> Increment:
    """angle_rad must already carry the firmware's angle-bug correction (oi.odometry helpers)."""
    s = 0.5 * (p.scale_left + p.scale_right)
    return Increment(s * distance_mm / 1000.0, s * angle_rad * p.firmware_wheel_base_m / p.wheel_base_m)


# Index of each bias in b (and their count): the Localizer keeps them in its state in this order.
BIAS_SCALE, BIAS_BASE, BIAS_DIFF = 0, 1, 2
N_BIAS = 3
Bias = tuple[float, float, float]


def biased_increment(inc: Increment, bias: Bias, wheel_base_m: float) -> tuple[Increment, np.ndarray]:
    """The increment the biases b make of a calibrated one, and J = ∂(ds, dθ)/∂b (2x3)."""
    s, beta, delta = bias
    ds0, dth0 = inc.ds, inc.dtheta
    k = 1.0 / (1.0 + beta)
    turn = (1.0 + s) * dth0 + delta * ds0 / wheel_base_m
    out = Increment((1.0 + s) * ds0 + 0.25 * delta * wheel_base_m * dth0, turn * k)
    J = np.array(
        [
            [ds0, 0.0, 0.25 * wheel_base_m * dth0],
            [dth0 * k, -turn * k * k, ds0 * k / wheel_base_m],
        ]
    )
    return out, J


def _chord(dtheta: float) -> tuple[float, float]:
    """c = sinc(dθ/2) and dc/d(dθ); series near 0 to avoid 0/0."""
    a = 0.5 * dtheta
    if abs(a) < 1e-4:
        a2 = a * a
        return 1.0 - a2 / 6.0, 0.5 * (-a / 3.0 + a * a2 / 30.0)
    s, c = math.sin(a), math.cos(a)
    return s / a, 0.5 * (a * c - s) / (a * a)


def _arc(th: float, inc: Increment) -> tuple[float, float, float, float]:
    """(c, dc/d(dθ), cos φ, sin φ) of a step from heading th, φ = th + dθ/2: what the motion,
    its Jacobians and its noise are all made of."""
    c, dc = _chord(inc.dtheta)
    phi = th + 0.5 * inc.dtheta
    return c, dc, math.cos(phi), math.sin(phi)


def arc_step(pose: Pose, inc: Increment) -> Pose:
    x, y, th = pose
    c, _, cp, sp = _arc(th, inc)
    return (x + c * inc.ds * cp, y + c * inc.ds * sp, wrap_angle(th + inc.dtheta))


def _state_jacobian(cds: float, cp: float, sp: float) -> np.ndarray:
    return np.array([[1.0, 0.0, -cds * sp], [0.0, 1.0, cds * cp], [0.0, 0.0, 1.0]])


def _increment_jacobian(c: float, dc: float, cp: float, sp: float, ds: float) -> np.ndarray:
    return np.array(
        [
            [c * cp, ds * (dc * cp - 0.5 * c * sp)],
            [c * sp, ds * (dc * sp + 0.5 * c * cp)],
            [0.0, 1.0],
        ]
    )


def jacobian_state(pose: Pose, inc: Increment) -> np.ndarray:
    """F = ∂f/∂(x, y, θ)."""
    c, _, cp, sp = _arc(pose[2], inc)
    return _state_jacobian(c * inc.ds, cp, sp)


def jacobian_increment(pose: Pose, inc: Increment) -> np.ndarray:
    """G = ∂f/∂(ds, dθ)  (3x2)."""
    c, dc, cp, sp = _arc(pose[2], inc)
    return _increment_jacobian(c, dc, cp, sp, inc.ds)


def increment_noise(inc: Increment, p: OdometryParams) -> tuple[float, float]:
    """(var ds, var dθ): zero when nothing moved, so a parked robot's covariance stays put."""
    ads = abs(inc.ds)
    return p.k_dist * ads, p.k_rot * abs(inc.dtheta) + p.k_slip * ads


def _noise(G: np.ndarray, inc: Increment, p: OdometryParams) -> np.ndarray:
    vds, vdth = increment_noise(inc, p)
    return (G * np.array([vds, vdth])) @ G.T


def process_noise(pose: Pose, inc: Increment, p: OdometryParams) -> np.ndarray:
    """Q = G M Gᵀ with M = diag(var ds, var dθ)."""
    return _noise(jacobian_increment(pose, inc), inc, p)


def predict_terms(pose: Pose, inc: Increment, p: OdometryParams) -> tuple[Pose, np.ndarray, np.ndarray]:
    """(arc_step, jacobian_state, process_noise) in one pass, with the same arithmetic as each.

    The EKF needs all three every stream frame; apart they compute the chord and the heading's
    sine and cosine three times over.
    """
    x, y, th = pose
    ds = inc.ds
    c, dc, cp, sp = _arc(th, inc)
    cds = c * ds
    moved = (x + cds * cp, y + cds * sp, wrap_angle(th + inc.dtheta))
    return moved, _state_jacobian(cds, cp, sp), _noise(_increment_jacobian(c, dc, cp, sp, ds), inc, p)


def predict_terms_biased(
    pose: Pose, bias: Bias, inc: Increment, p: OdometryParams
) -> tuple[Pose, np.ndarray, np.ndarray]:
    """predict_terms for the calibrated increment `inc` corrected by the biases b:
    (f(pose, inc'), ∂f/∂(pose, b) (3x6), Q), inc' = biased_increment(inc, b).

    Q is the noise of the measured increment (the wheels' slip does not depend on b), carried
    through the biased step. Written out in floats: this runs every stream frame, and the 2x3
    and 3x3 products as numpy calls cost more than the arithmetic.
    """
    x, y, th = pose
    s, beta, delta = bias
    b = p.wheel_base_m
    ds0, dth0 = inc.ds, inc.dtheta
    k = 1.0 / (1.0 + beta)
    turn = (1.0 + s) * dth0 + delta * ds0 / b
    ds, dth = (1.0 + s) * ds0 + 0.25 * delta * b * dth0, turn * k
    c, dc = _chord(dth)
    phi = th + 0.5 * dth
    cp, sp = math.cos(phi), math.sin(phi)
    cds = c * ds
    moved = (x + cds * cp, y + cds * sp, wrap_angle(th + dth))
    # G = ∂f/∂(ds, dθ) (its last row is (0, 1)) and J = ∂(ds, dθ)/∂b (J[0][1] = 0).
    g00, g01 = c * cp, ds * (dc * cp - 0.5 * c * sp)
    g10, g11 = c * sp, ds * (dc * sp + 0.5 * c * cp)
    j00, j02 = ds0, 0.25 * b * dth0
    j10, j11, j12 = dth0 * k, -turn * k * k, ds0 * k / b
    F = np.array(
        [
            [1.0, 0.0, -cds * sp, g00 * j00 + g01 * j10, g01 * j11, g00 * j02 + g01 * j12],
            [0.0, 1.0, cds * cp, g10 * j00 + g11 * j10, g11 * j11, g10 * j02 + g11 * j12],
            [0.0, 0.0, 1.0, j10, j11, j12],
        ]
    )
    vds, vdth = increment_noise(inc, p)
    q01 = vds * g00 * g10 + vdth * g01 * g11
    q02, q12 = vdth * g01, vdth * g11
    Q = np.array(
        [
            [vds * g00 * g00 + vdth * g01 * g01, q01, q02],
            [q01, vds * g10 * g10 + vdth * g11 * g11, q12],
            [q02, q12, vdth],
        ]
    )
    return moved, F, Q
