"""Constant-velocity predictors for the two filters of a track (angles; range).

State layout: [positions (k), velocities (k)]. Angles: k = 2, [az, el, az_dot, el_dot];
range: k = 1, [r, r_dot]. Process noise: white acceleration of PSD q per axis,
Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] per axis.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from visafe.fusion.states import FusionError, GaussianState, wrap_angle

_tuple_new = tuple.__new__


class Predictor(ABC):
    """Predicts a Gaussian state forward in time."""

    @abstractmethod
    def predict(self, prior: GaussianState, time_s: float) -> GaussianState:
        """``prior`` propagated to ``time_s`` (a time before the prior returns it unchanged)."""


class ConstantVelocityPredictor(Predictor):
    """Linear constant-velocity model in ``n_axes`` axes with white-acceleration noise.

    Args:
        n_axes: number of position axes k (state size 2k).
        q: PSD of the white acceleration, (units/s^2)^2 / Hz, same on every axis.
    """

    def __init__(self, n_axes: int, q: float) -> None:
        if n_axes < 1:
            raise FusionError(f"n_axes: {n_axes!r}; allowed: an int >= 1")
        if not (q > 0.0 and math.isfinite(q)):
            raise FusionError(f"q: {q!r}; allowed: a finite value > 0")
        k = n_axes
        self._q = q
        eye = np.eye(k)
        zero = np.zeros((k, k))
        self._n = 2 * k
        self._A = np.block([[zero, eye], [zero, zero]])
        self._Q3 = q * np.block([[eye, zero], [zero, zero]]) / 3.0
        self._Q2 = q * np.block([[zero, eye], [eye, zero]]) / 2.0
        self._Q1 = q * np.block([[zero, zero], [zero, eye]])
        self._I = np.eye(self._n)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def transition(self, dt_s: float) -> np.ndarray:
        """(2k, 2k) transition matrix over ``dt_s`` seconds."""
        return self._I + dt_s * self._A

    def process_noise(self, dt_s: float) -> np.ndarray:
        """(2k, 2k) process noise covariance over ``dt_s`` seconds."""
        return (dt_s**3) * self._Q3 + (dt_s**2) * self._Q2 + dt_s * self._Q1

    def predict(self, prior: GaussianState, time_s: float) -> GaussianState:
        """``prior`` propagated to ``time_s``."""
        dt = time_s - prior.time_s
        if dt <= 0.0:
            return prior
        key = round(dt, 9)
        mats = self._cache.get(key)
        if mats is None:
            # The fusion's steps repeat a few dt values (frame period, latency, 1/24 s).
            if len(self._cache) > 256:
                self._cache.clear()
            F = self.transition(dt)
            mats = (F, F.T.copy(), self.process_noise(dt))
            self._cache[key] = mats
        F, Ft, Q = mats
        x = F @ prior.x
        P = F @ prior.P @ Ft + Q
        return GaussianState(x=self._post(x), P=P, time_s=time_s)

    def _post(self, x: np.ndarray) -> np.ndarray:
        """Normalise a predicted mean (hook; e.g. wrap an angle)."""
        return x


class AnglePredictor(ConstantVelocityPredictor):
    """Constant angular rate in azimuth and elevation; the azimuth is wrapped to [-pi, pi)."""

    def __init__(self, q_angle_rad2_s3: float) -> None:
        super().__init__(n_axes=2, q=q_angle_rad2_s3)

    def predict(self, prior: GaussianState, time_s: float) -> GaussianState:
        """``prior`` propagated to ``time_s`` (block form of F P F^T + Q, in floats)."""
        dt = time_s - prior.time_s
        if dt <= 0.0:
            return prior
        # P = [[A, B], [B^T, C]] (2 x 2 blocks: angles, angle-rate cross terms, rates).
        a00, a01, b00, b01, _, a11, b10, b11, _, _, c00, c01, _, _, _, c11 = prior.Pt
        x0, x1, x2, x3 = prior.xt
        q, d2 = self._q, dt * dt
        q3, q2, q1 = q * d2 * dt / 3.0, q * d2 / 2.0, q * dt
        # A' = A + dt (B + B^T) + dt^2 C + Q3, B' = B + dt C + Q2, C' = C + Q1.
        n00 = a00 + 2.0 * dt * b00 + d2 * c00 + q3
        n01 = a01 + dt * (b01 + b10) + d2 * c01
        n11 = a11 + 2.0 * dt * b11 + d2 * c11 + q3
        m00, m01 = b00 + dt * c00 + q2, b01 + dt * c01
        m10, m11 = b10 + dt * c01, b11 + dt * c11 + q2
        c00q, c11q = c00 + q1, c11 + q1
        az = x0 + dt * x2
        if not (-math.pi <= az < math.pi):
            az = wrap_angle(az)
        return _tuple_new(
            GaussianState,
            (
                (az, x1 + dt * x3, x2, x3),
                (n00, n01, m00, m01, n01, n11, m10, m11, m00, m10, c00q, c01, m01, m11, c01, c11q),
                time_s,
            ),
        )

    def _post(self, x: np.ndarray) -> np.ndarray:
        """Wrap the azimuth."""
        if not (-math.pi <= x[0] < math.pi):
            x[0] = wrap_angle(float(x[0]))
        return x


class RangePredictor(ConstantVelocityPredictor):
    """Constant range rate; the predicted range is kept at or above ``min_range_m``."""

    def __init__(self, q_range_m2_s3: float, min_range_m: float = 1.0) -> None:
        super().__init__(n_axes=1, q=q_range_m2_s3)
        self._min_range_m = min_range_m

    def predict(self, prior: GaussianState, time_s: float) -> GaussianState:
        """``prior`` propagated to ``time_s`` (F P F^T + Q written out in floats)."""
        dt = time_s - prior.time_s
        if dt <= 0.0:
            return prior
        p00, p01, _, p11 = prior.Pt
        r, v = prior.xt
        q, d2 = self._q, dt * dt
        n00 = p00 + 2.0 * dt * p01 + d2 * p11 + q * d2 * dt / 3.0
        n01 = p01 + dt * p11 + q * d2 / 2.0
        r_new = max(r + dt * v, self._min_range_m)
        return _tuple_new(GaussianState, ((r_new, v), (n00, n01, n01, p11 + q * dt), time_s))

    def _post(self, x: np.ndarray) -> np.ndarray:
        """Clamp the range (the log-range measurement needs r > 0)."""
        if x[0] < self._min_range_m:
            x[0] = self._min_range_m
        return x
