"""Kalman updaters of the two filters of a track.

Angles: linear measurement z = [az, el] of the state [az, el, az_dot, el_dot], noise
R = sigma_px^2 J J^T from the pixel noise through the unprojection's Jacobian; the
azimuth innovation is wrapped to [-pi, pi). Range: extended Kalman update on the log of
the range (the detector's range noise is log-normal), z = ln r, H = [1/r, 0],
R = sigma_log^2.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from visafe.fusion.states import GaussianState, LosMeasurement, wrap_angle

_tuple_new = tuple.__new__


class Updater(ABC):
    """Corrects a predicted state with one measurement."""

    @abstractmethod
    def normalised_innovation(self, prediction: GaussianState, measurement: LosMeasurement) -> float:
        """Squared Mahalanobis distance of the measurement's innovation (NIS), dimensionless."""

    @abstractmethod
    def update(self, prediction: GaussianState, measurement: LosMeasurement) -> GaussianState:
        """Return the posterior of ``prediction`` given ``measurement`` (same time)."""


class AngleUpdater(Updater):
    """Kalman update of [az, el, az_dot, el_dot] with a measured azimuth and elevation.

    Args:
        sigma_angle_px: 1-sigma of the detector's centre, px.
    """

    def __init__(self, sigma_angle_px: float) -> None:
        self._var_px = sigma_angle_px * sigma_angle_px

    def measurement_noise(self, measurement: LosMeasurement) -> np.ndarray:
        """(2, 2) covariance of [az, el], rad^2."""
        J = measurement.J_angles_px
        return self._var_px * (J @ J.T)

    def _innovation(
        self, prediction: GaussianState, measurement: LosMeasurement
    ) -> tuple[float, float, float, float, float, float]:
        """Innovation nu (2) and the inverse innovation covariance S^-1 (i00, i01, i10, i11)."""
        j00, j01, j10, j11 = measurement.J_t
        v = self._var_px
        P = prediction.Pt
        x = prediction.xt
        nu0 = wrap_angle(measurement.azimuth_rad - x[0])
        nu1 = measurement.elevation_rad - x[1]
        r01 = v * (j00 * j10 + j01 * j11)
        n = len(x)
        s00 = P[0] + v * (j00 * j00 + j01 * j01)
        s01 = P[1] + r01
        s10 = P[n] + r01
        s11 = P[n + 1] + v * (j10 * j10 + j11 * j11)
        det = s00 * s11 - s01 * s10
        return nu0, nu1, s11 / det, -s01 / det, -s10 / det, s00 / det

    def normalised_innovation(self, prediction: GaussianState, measurement: LosMeasurement) -> float:
        """NIS of the angle innovation (2 degrees of freedom)."""
        nu0, nu1, i00, i01, i10, i11 = self._innovation(prediction, measurement)
        return nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i10 * nu0 + i11 * nu1)

    def update(self, prediction: GaussianState, measurement: LosMeasurement) -> GaussianState:
        """Return the posterior angle state; azimuth wrapped to [-pi, pi)."""
        nu0, nu1, i00, i01, i10, i11 = self._innovation(prediction, measurement)
        if len(prediction.xt) != 4:
            P = prediction.P
            PHt = P[:, :2]  # P H^T with H = [I 0]
            K = PHt @ np.array([[i00, i01], [i10, i11]])
            x = prediction.x + K @ np.array([nu0, nu1])
            x[0] = wrap_angle(float(x[0]))
            P_new = P - K @ PHt.T
            P_new += P_new.T
            P_new *= 0.5
            return GaussianState(x=x, P=P_new, time_s=prediction.time_s)
        # Unrolled for the 4-state filter (symmetric P): K = P H^T S^-1, P' = P - K H P.
        p00, p01, p02, p03, _, p11, p12, p13, _, _, p22, p23, _, _, _, p33 = prediction.Pt
        x0, x1, x2, x3 = prediction.xt
        k00, k01 = p00 * i00 + p01 * i10, p00 * i01 + p01 * i11
        k10, k11 = p01 * i00 + p11 * i10, p01 * i01 + p11 * i11
        k20, k21 = p02 * i00 + p12 * i10, p02 * i01 + p12 * i11
        k30, k31 = p03 * i00 + p13 * i10, p03 * i01 + p13 * i11
        n00 = p00 - k00 * p00 - k01 * p01
        n01 = p01 - k00 * p01 - k01 * p11
        n02 = p02 - k00 * p02 - k01 * p12
        n03 = p03 - k00 * p03 - k01 * p13
        n11 = p11 - k10 * p01 - k11 * p11
        n12 = p12 - k10 * p02 - k11 * p12
        n13 = p13 - k10 * p03 - k11 * p13
        n22 = p22 - k20 * p02 - k21 * p12
        n23 = p23 - k20 * p03 - k21 * p13
        n33 = p33 - k30 * p03 - k31 * p13
        az = wrap_angle(x0 + k00 * nu0 + k01 * nu1)
        return _tuple_new(
            GaussianState,
            (
                (
                    az,
                    x1 + k10 * nu0 + k11 * nu1,
                    x2 + k20 * nu0 + k21 * nu1,
                    x3 + k30 * nu0 + k31 * nu1,
                ),
                (n00, n01, n02, n03, n01, n11, n12, n13, n02, n12, n22, n23, n03, n13, n23, n33),
                prediction.time_s,
            ),
        )


class LogRangeUpdater(Updater):
    """Extended Kalman update of [r, r_dot] with the log of the measured range.

    Args:
        sigma_log_range: 1-sigma of ln(measured range) (log-normal noise).
    """

    def __init__(self, sigma_log_range: float) -> None:
        self._var = sigma_log_range * sigma_log_range

    def _innovation(
        self, prediction: GaussianState, measurement: LosMeasurement
    ) -> tuple[float, float, float]:
        r = prediction.xt[0]
        nu = math.log(measurement.range_m) - math.log(r)
        S = prediction.Pt[0] / (r * r) + self._var
        return nu, S, r

    def normalised_innovation(self, prediction: GaussianState, measurement: LosMeasurement) -> float:
        """NIS of the log-range innovation (1 degree of freedom)."""
        nu, S, _ = self._innovation(prediction, measurement)
        return nu * nu / S

    def update(self, prediction: GaussianState, measurement: LosMeasurement) -> GaussianState:
        """Return the posterior range state."""
        p00, p01, p10, p11 = prediction.Pt
        r, r_dot = prediction.xt
        nu = math.log(measurement.range_m) - math.log(r)
        S = p00 / (r * r) + self._var
        # H = [1/r, 0]: P H^T = [p00, p10] / r, H P = [p00, p01] / r.
        h0, h1 = p00 / r, p10 / r
        k0, k1 = h0 / S, h1 / S
        off = 0.5 * ((p01 - k0 * p01 / r) + (p10 - k1 * h0))
        return _tuple_new(
            GaussianState,
            (
                (r + k0 * nu, r_dot + k1 * nu),
                (p00 - k0 * h0, off, off, p11 - k1 * p01 / r),
                prediction.time_s,
            ),
        )
