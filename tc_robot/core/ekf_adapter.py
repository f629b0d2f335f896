"""The one module that touches filterpy (pinned 2.0.0), so an upgrade or a swap is one place.

The Localizer hands in everything already computed (the propagated state, F, Q for a predict; z, h(x),
H, R and the wrapped residual y for an update) and filterpy does the Kalman algebra:

    predict:  x' = f(x, u)           P' = F P Fᵀ + Q
    update:   S = H P Hᵀ + R         K = P Hᵀ S⁻¹       x' = x + K y
              P' = (I - K H) P (I - K H)ᵀ + K R Kᵀ       (Joseph form, done by filterpy)

Gating is NOT done here (nor with filterpy's `mahalanobis`, which raised on numpy 2 in 1.4.5; on
2.0.0 it works but we keep our own `solve`-based d² so the gate does not depend on it).
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter


class _PropagatedEKF(ExtendedKalmanFilter):
    # filterpy's predict() computes x = F x + B u; our motion model is nonlinear and already
    # integrated, so the "control" u carries the propagated state itself.
    def predict_x(self, u=0):
        self.x = u


class EkfAdapter:
    """State x (n,), covariance P (n, n); column vectors stay inside."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray) -> None:
        self._f = _PropagatedEKF(dim_x=len(x0), dim_z=1)
        self.set_state(x0, P0)

    @property
    def x(self) -> np.ndarray:
        return self._f.x[:, 0]

    @property
    def P(self) -> np.ndarray:
        return self._f.P

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        """Also how the state grows or shrinks (filterpy sizes its identity once, at construction)."""
        if len(x) != self._f.dim_x:
            self._f = _PropagatedEKF(dim_x=len(x), dim_z=1)
        self._f.x = np.asarray(x, dtype=float).reshape(-1, 1).copy()
        self._f.P = _symmetric(np.asarray(P, dtype=float))

    def predict(self, x_new: np.ndarray, F: np.ndarray, Q: np.ndarray) -> None:
        """x ← x_new (= f(x, u), computed by the motion model), P ← F P Fᵀ + Q."""
        self._f.F = F
        self._f.Q = Q
        self._f.predict(u=np.asarray(x_new, dtype=float).reshape(-1, 1))
        self._f.P = _symmetric(self._f.P)

    def update(
        self,
        z: np.ndarray,
        hx: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
        y: np.ndarray,
        consider: slice | None = None,
    ) -> None:
        """One EKF update with a precomputed (already wrapped) residual y = z ⊖ h(x).

        consider: states that this update must not move (a Schmidt "consider" update: their gain
        rows are zero, their own covariance stays, and P stays the covariance of what we estimate).
        """
        if consider is not None:
            self._consider_update(H, R, y, consider)
            return
        y_col = np.asarray(y, dtype=float).reshape(-1, 1)
        hx_col = np.asarray(hx, dtype=float).reshape(-1, 1)
        self._f.dim_z = len(y_col)
        self._f.update(
            np.asarray(z, dtype=float).reshape(-1, 1),
            HJacobian=lambda _x: H,
            Hx=lambda _x: hx_col,
            R=R,
            residual=lambda _z, _h: y_col,
        )
        self._f.P = _symmetric(self._f.P)

    def _consider_update(self, H: np.ndarray, R: np.ndarray, y: np.ndarray, consider: slice) -> None:
        # filterpy only has the optimal gain; with rows of it forced to zero the Joseph form
        # (valid for any gain) gives the covariance: P' = (I - K H) P (I - K H)ᵀ + K R Kᵀ.
        f = self._f
        H = np.asarray(H, dtype=float).reshape(-1, f.dim_x)
        PHt = f.P @ H.T
        K = PHt @ np.linalg.inv(H @ PHt + R)
        K[consider, :] = 0.0
        f.x = f.x + K @ np.asarray(y, dtype=float).reshape(-1, 1)
        I_KH = np.eye(f.dim_x) - K @ H
        f.P = _symmetric(I_KH @ f.P @ I_KH.T + K @ R @ K.T)


def _symmetric(P: np.ndarray) -> np.ndarray:
    # Round-off makes P drift asymmetric over thousands of steps; keep it exactly symmetric.
    S = P + P.T
    S *= 0.5  # in place: the same product as 0.5 * (P + P.T), one array fewer
    return S
