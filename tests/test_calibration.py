"""Calibration: TOML format (round trip, errors naming file and field), tether conversions, and the
fit recovering known scale errors from a synthetic calibration log (raw bytes)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tc_robot.core import calibration as C
from tc_robot.core import odometry_model as om
from tc_robot.core.oi.stream import encode_stream_frame
from tc_robot.core.profiles import load_profile, profile_names
from tc_robot.core.tether_proto import TetherReading, encode_tether_line
from tc_robot.errors import ConfigError

PROFILE = load_profile("create2")
REPO = Path(__file__).resolve().parents[1]


def test_default_calibration_exists_and_loads_for_every_profile():
    for name in profile_names():
        cal = C.load_calibration(REPO / "calibration" / "default.toml", load_profile(name))
        assert cal.wheel_scale_left == 1.0 and cal.gate_sigmas > 0
    # Bare names resolve inside calibration/.
    assert C.resolve_calibration_path("default").name == "default.toml"


def test_bias_priors_read_and_round_trip(tmp_path):
    f = tmp_path / "b.toml"
    f.write_text("format = 1\n[odometry]\nsigma_wheel_scale = 0.004\nsigma_wheel_base = 0.0\nk_bias = 1e-9\n")
    cal = C.load_calibration(f)
    assert (cal.sigma_wheel_scale, cal.sigma_wheel_base, cal.k_bias) == (0.004, 0.0, 1e-9)
    assert cal.sigma_wheel_diff == C.Calibration().sigma_wheel_diff  # omitted: the default
    C.save_calibration(cal, tmp_path / "c.toml")
    assert C.load_calibration(tmp_path / "c.toml") == replace(cal, source=str(tmp_path / "c.toml"))
    with pytest.raises(ConfigError):
        C.with_values(cal, sigma_wheel_diff=-1.0)


def test_profile_section_overrides_common_values(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("format = 1\n[odometry]\nk_rot = 0.001\n[profiles.create1.odometry]\nk_rot = 0.01\n")
    assert C.load_calibration(f, "create2").k_rot == 0.001
    assert C.load_calibration(f, load_profile("create1")).k_rot == 0.01


def test_round_trip(tmp_path):
    cal = C.Calibration(
        wheel_scale_left=1.01,
        wheel_scale_right=0.99,
        wheel_base_m=0.2361,
        reel_metres_per_tick=0.000501,
        bearing_offset_rad=-0.02,
        profile="create2",
        uncertainty={"wheel_base_m": 0.0003},
    )
    path = tmp_path / "x.toml"
    C.save_calibration(cal, path, header="fitted by a test")
    back = C.load_calibration(path)
    assert back == replace(cal, source=str(path))
    assert back.uncertainty == {"wheel_base_m": 0.0003}
    assert back.source == str(path)
    # None fields stay None (the profile's value is used).
    C.save_calibration(C.Calibration(), path)
    assert C.load_calibration(path).wheel_base_m is None


@pytest.mark.parametrize(
    "text,field",
    [
        ("[odometry]\nwheel_scale_left = 'big'\n", "odometry.wheel_scale_left"),
        ("[odometry]\nwheel_scale_lft = 1.0\n", "odometry.wheel_scale_lft"),
        ("[tether]\nsigma_payout_m = -0.1\n", "tether.sigma_payout_m"),
        ("[odometry]\nwheel_scale_right = 3.0\n", "odometry.wheel_scale_right"),
        ("format = 7\n", "format"),
        ("[odometry\n", "toml"),
        ("colour = 'red'\n", "colour"),
        ("[odometry]\nsigma_wheel_base = -0.01\n", "odometry.sigma_wheel_base"),
        ("[odometry]\nsigma_wheel_scale = 0.5\n", "odometry.sigma_wheel_scale"),
        ("[odometry]\nk_bias = 'none'\n", "odometry.k_bias"),
    ],
)
def test_bad_files_name_file_and_field(tmp_path, text, field):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        C.load_calibration(f)
    assert e.value.field == field
    assert str(f) in str(e.value)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="no such calibration file"):
        C.load_calibration(tmp_path / "nope.toml")


def test_tether_conversions():
    cal = C.Calibration(reel_metres_per_tick=0.0005, bearing_offset_rad=0.1)
    assert cal.payout_m(2000, PROFILE) == pytest.approx(1.0)
    assert C.Calibration().payout_m(2000, PROFILE) == pytest.approx(
        1.0 / PROFILE.tether.ticks_per_metre * 2000
    )
    assert cal.bearing_rad(1024, PROFILE) == pytest.approx(math.pi / 2 + 0.1)
    assert cal.bearing_rad(2048, PROFILE) == pytest.approx(-math.pi + 0.1)
    assert cal.bearing_rad(None, PROFILE) is None


# --- synthetic calibration log ------------------------------------------------------------------

TRUE = {
    "wheel_scale_left": 1.008,
    "wheel_scale_right": 0.994,
    "wheel_base_m": 0.2392,
    "reel_metres_per_tick": 1.004 / 2000.0,
    "bearing_offset_rad": 0.05,
}


def synthetic_log(seed: int, truth: dict, bearing: bool = True, noisy: bool = True):
    """Raw /oi/rx and /tether/rx chunks of the calibration drive: out 2.4 m, two turns CCW, two CW,
    half a turn, back. Commanded wheel counts are integers; the true motion has the given errors."""
    rng = np.random.default_rng(seed)
    mpc = PROFILE.metres_per_count
    true_p = om.OdometryParams(
        "encoders",
        mpc,
        truth["wheel_base_m"],
        0.235,
        scale_left=truth["wheel_scale_left"],
        scale_right=truth["wheel_scale_right"],
    )
    per_rev_spin = 2 * math.pi * 0.235 / 2 / mpc  # counts per wheel for one nominal turn
    legs = [(7, 7, 770), (-5, 5, int(2 * per_rev_spin / 5)), (5, -5, int(2 * per_rev_spin / 5))]
    legs += [(5, -5, int(0.5 * per_rev_spin / 5)), (7, 7, 770)]
    ids = (43, 44)
    left = right = 30000
    pose = (0.0, 0.0, 0.0)
    t = 0.0
    oi, teth = [], []
    m = truth["reel_metres_per_tick"]
    seq = 0
    oi.append((t, encode_stream_frame(ids, {43: left - 65536 * (left > 32767), 44: right})))
    far = 0.0  # true range of the far stop (what the tape measures)
    for dl, dr, n in legs:
        far = far or math.hypot(pose[0], pose[1])
        for _ in range(n):
            t += 0.015
            left, right = (left + dl) & 0xFFFF, (right + dr) & 0xFFFF
            pose = om.arc_step(pose, om.increment_from_counts(dl, dr, true_p))
            s16 = {43: ((left + 32768) & 0xFFFF) - 32768, 44: ((right + 32768) & 0xFFFF) - 32768}
            oi.append((t, encode_stream_frame(ids, s16)))
            r = math.hypot(pose[0], pose[1]) + (rng.normal(0, 0.002) if noisy else 0.0)
            b = None
            if bearing and r > 0.01:
                z = math.atan2(-pose[1], -pose[0]) - pose[2] - truth["bearing_offset_rad"]
                z += rng.normal(0, math.radians(0.5)) if noisy else 0.0
                b = round((z % math.tau) / math.tau * 4096) % 4096
            line = encode_tether_line(TetherReading(seq, max(0, round(r / m)), b, "OK"), 4096)
            seq = (seq + 1) & 0xFFFF
            teth.append((t + 0.001, line))
    return oi, teth, far, pose


def _rel(a, b):
    return abs(a - b) / abs(b)


def test_fit_recovers_all_scale_errors_with_a_measured_leg():
    oi, teth, far, _ = synthetic_log(1, TRUE)
    run = C.run_from_rx(oi, teth, PROFILE)
    assert run.has_bearing and len(run.odo_t) > 2000
    # The far stop is measured with a tape (here: the true range of the far point, to 1 mm).
    fit = C.fit_calibration(run, PROFILE, leg_m=round(far, 3))
    for k in ("wheel_scale_left", "wheel_scale_right", "wheel_base_m", "reel_metres_per_tick"):
        assert _rel(fit.values[k], TRUE[k]) < 0.005, (k, fit.values[k], TRUE[k])
        assert fit.sigmas[k] > 0
    assert fit.values["bearing_offset_rad"] == pytest.approx(TRUE["bearing_offset_rad"], abs=0.005)
    cal = fit.calibration
    assert cal.wheel_base_m == fit.values["wheel_base_m"]
    assert 0.0015 < fit.payout_rms_m < 0.003  # the 2 mm reel noise (+ quantisation)
    assert any("wheel_base_m" in line for line in fit.report_lines())


def test_fit_with_the_reel_as_reference():
    truth = TRUE | {"reel_metres_per_tick": 1 / 2000.0}
    oi, teth, _, _ = synthetic_log(2, truth)
    fit = C.fit_calibration(C.run_from_rx(oi, teth, PROFILE), PROFILE, reference="reel")
    for k in ("wheel_scale_left", "wheel_scale_right", "wheel_base_m"):
        assert _rel(fit.values[k], truth[k]) < 0.005, k
    # Uncertainties are honest: the true value lies within 4σ.
    for k in ("wheel_scale_left", "wheel_scale_right", "wheel_base_m"):
        assert abs(fit.values[k] - truth[k]) < 4 * fit.sigmas[k] + 1e-5, k


def test_fit_without_bearing_fits_the_mean_scale_only():
    truth = TRUE | {"wheel_scale_left": 1.012, "wheel_scale_right": 1.012, "wheel_base_m": 0.235}
    truth |= {"reel_metres_per_tick": 1 / 2000.0}
    oi, teth, _, _ = synthetic_log(3, truth, bearing=False)
    fit = C.fit_calibration(C.run_from_rx(oi, teth, PROFILE), PROFILE)
    assert _rel(fit.values["wheel_scale_left"], 1.012) < 0.002
    assert "wheel_base_m" not in fit.values and fit.calibration.wheel_base_m is None


def test_fitted_calibration_removes_dead_reckoning_drift():
    oi, teth, far, truth_end = synthetic_log(4, TRUE, noisy=False)
    run = C.run_from_rx(oi, teth, PROFILE)
    fit = C.fit_calibration(run, PROFILE, leg_m=far)
    nominal = C.dead_reckon(run, PROFILE, 1.0, 0.0, PROFILE.wheel_base_m)[-1]
    c = fit.calibration
    s = 0.5 * (c.wheel_scale_left + c.wheel_scale_right)
    d = (c.wheel_scale_right - c.wheel_scale_left) / s
    fitted = C.dead_reckon(run, PROFILE, s, d, c.wheel_base_m)[-1]
    # Nominal odometry ends tens of cm from where the robot really is; the fitted one within 1 cm.
    assert math.hypot(nominal[0] - truth_end[0], nominal[1] - truth_end[1]) > 0.2
    assert math.hypot(fitted[0] - truth_end[0], fitted[1] - truth_end[1]) < 0.01


def test_calibrate_command_fits_a_recorded_log(tmp_path, capsys):
    from tc_robot.cli import main
    from tc_robot.shell.recorder import FlightRecorder

    oi, teth, far, _ = synthetic_log(5, TRUE)
    rec = FlightRecorder(tmp_path, prefix="cal", fsync_interval_s=None, recover_unfinished=False)
    rec.metadata("profile", {"name": "create2"})
    for (t, data), kind in sorted([(c, "/oi/rx") for c in oi] + [(c, "/tether/rx") for c in teth]):
        rec.write_bytes(kind, t, data)
    rec.close()
    log = next(tmp_path.glob("*.mcap"))
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", str(log), "-o", str(out), "--leg-m", f"{far:.3f}"]) == 0
    printed = capsys.readouterr().out
    assert "wheel_base_m" in printed and "±" in printed
    cal = C.load_calibration(out, PROFILE)
    assert _rel(cal.wheel_base_m, TRUE["wheel_base_m"]) < 0.005
    assert _rel(cal.reel_metres_per_tick, TRUE["reel_metres_per_tick"]) < 0.005
    assert cal.uncertainty["wheel_base_m"] > 0
