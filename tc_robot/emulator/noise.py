"""Seeded noise: how the true motion and the analog sensors differ from what the robot measures.

"none" is exact (apart from encoder quantisation, which the OI machine always applies). "realistic"
is sized so that pure odometry drifts the way the paper's robot did: a few cm to a few tens of cm
over a 50-100 m coverage run, with heading error that grows. The systematic parts (wheel scale,
wheel base) are what a calibration removes; the random walk (slip) is what the EKF must fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MODES = ("none", "realistic")


@dataclass
class NoiseModel:
    rng: np.random.Generator
    scale_right: float = 1.0  # true ground travel / wheel surface travel
    scale_left: float = 1.0
    base_scale: float = 1.0  # true effective wheel base / nominal
    slip_m_per_sqrt_m: float = 0.0  # random walk of each wheel's ground travel
    analog_sigma: float = 0.0  # counts, on 0-4095 signals
    reel_sigma_m: float = 0.0  # payout encoder noise
    bearing_sigma_rad: float = 0.0
    enabled: bool = False
    _normals: list = field(default_factory=list, repr=False)

    def _normal(self) -> float:
        # Scalar Generator.normal calls cost microseconds each; draw them in blocks.
        if not self._normals:
            self._normals = self.rng.standard_normal(4096).tolist()
        return self._normals.pop()

    @classmethod
    def make(cls, mode: str, seed: int) -> NoiseModel:
        if mode not in MODES:
            raise ValueError(f"noise: expected one of {', '.join(MODES)}, got {mode!r}")
        rng = np.random.default_rng(seed)
        if mode == "none":
            return cls(rng)
        # A common scale error of ~1% (tyre wear, floor) and a left/right difference of ~0.2%: the
        # difference alone turns a straight 2.5 m leg by ~1 degree, which is what we see on Creates.
        common = rng.normal(0.0, 0.01)
        diff = rng.normal(0.0, 0.002)
        return cls(
            rng,
            scale_right=1.0 + common + diff / 2,
            scale_left=1.0 + common - diff / 2,
            base_scale=1.0 + rng.normal(0.0, 0.01),
            slip_m_per_sqrt_m=0.001,
            analog_sigma=15.0,
            reel_sigma_m=0.002,
            bearing_sigma_rad=math.radians(0.5),
            enabled=True,
        )

    def ground_travel(self, right_m: float, left_m: float) -> tuple[float, float]:
        """True ground travel of each wheel for the given wheel surface travel in one step."""
        if not self.enabled:
            return right_m, left_m
        r = right_m * self.scale_right
        l_ = left_m * self.scale_left
        if self.slip_m_per_sqrt_m and (right_m or left_m):
            normals = self._normals
            if len(normals) >= 2:
                sr, sl = normals.pop(), normals.pop()  # what two _normal() calls return
            else:
                sr, sl = self._normal(), self._normal()
            r += sr * self.slip_m_per_sqrt_m * math.sqrt(abs(right_m))
            l_ += sl * self.slip_m_per_sqrt_m * math.sqrt(abs(left_m))
        return r, l_

    def analog(self, value: float, hi: int = 4095) -> int:
        if self.enabled and self.analog_sigma and value > 0:
            normals = self._normals
            value += (normals.pop() if normals else self._normal()) * self.analog_sigma
        v = round(value)  # an int, clamped to 0..hi
        return 0 if v < 0 else hi if v > hi else v

    def analog_many(self, values, hi: int = 4095) -> list[int]:
        """[analog(v, hi) for v in values] (a sequence): the same draws in the same order, in one call."""
        if not (self.enabled and self.analog_sigma):
            return [0 if v < 0 else hi if v > hi else v for v in map(round, values)]
        if not any(values):
            return [0] * len(values)  # no signal: no noise, all 0
        sigma, out = self.analog_sigma, []
        for value in values:
            if value > 0:
                normals = self._normals
                v = round(value + (normals.pop() if normals else self._normal()) * sigma)
                out.append(0 if v < 0 else hi if v > hi else v)
            else:
                out.append(0)  # no signal, no noise: rounds and clamps to 0
        return out

    def reel(self, length_m: float) -> float:
        if not self.enabled:
            return length_m
        return length_m + self._normal() * self.reel_sigma_m

    def bearing(self, angle: float) -> float:
        if not self.enabled:
            return angle
        return angle + self._normal() * self.bearing_sigma_rad
