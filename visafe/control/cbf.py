"""The CBF's geometry: range, bearing, their rates and the barrier (DESIGN.md section 5).

Horizontal plane, NED North/East. p = p_int - p_own, d = |p|, theta = atan2(p_E, p_N) the
intruder's azimuth from the ownship, alpha = theta + pi the line of sight from the intruder to
the ownship, e = [cos alpha, sin alpha]. Unicycle ownship (v_own, chi_own) with input
u = [v_own_dot, chi_own_dot]; constant-velocity intruder (v_int, chi_int).

    d_dot  = v_own cos(alpha - chi_own) - v_int cos(alpha - chi_int)
    d_ddot = a . u + b,  a = [cos(alpha - chi_own), v_own sin(alpha - chi_own)],
                         b = (v_own sin(alpha - chi_own) - v_int sin(alpha - chi_int))^2 / d
    h      = c + d_thr^n - d^n - k d_dot                    (h <= 0 is safe)
    h_dot  = -n d^(n-1) d_dot - k (a . u + b)
    h_dot <= -lambda h   <=>   k a . u >= lambda h - n d^(n-1) d_dot - k b

These are the paper's equations with its sign slips corrected; the unit tests prove them
against finite differences of the simulated geometry. Scalars use ``math`` (this runs every
control tick, inside the certify budget).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visafe.control.errors import ControlError

MIN_HORIZON_S = 30.0
"""Least closest-approach horizon of the backup barrier, s: longer than any backup's turn
(at most pi / Omega(v_max) = 11.3 s on the default box), so every arc is searched whole."""


@dataclass(frozen=True)
class CBFParams:
    """Parameters of the barrier; the paper's tuned values are the defaults (card values).

    Attributes:
        k: weight of d_dot in h, s.
        c: offset of h (units of d^n, any sign).
        n: exponent of the distance terms, dimensionless (0 < n).
        lam: class-K gain of the condition h_dot <= -lam h, 1/s (> 0).
        d_thr_m: separation the barrier protects, m (> 0); set by the card.
        margin_m: the "backup" barrier's margin on top of d_thr, m (>= 0; 0 = none): it
            keeps the predicted closest approach at d_thr + margin (BARRIERS.md, section 2).
            Not used by the paper's barrier.
        horizon_s: the "backup" barrier's closest-approach horizon, s (0 = none, else >=
            ``MIN_HORIZON_S``). Not used by the paper's barrier.
    """

    k: float = 0.2
    c: float = 0.01
    n: float = 0.3
    lam: float = 0.2
    d_thr_m: float = 30.0
    margin_m: float = 0.0
    horizon_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("k", "n", "lam", "d_thr_m"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ControlError(f"CBFParams: {name} must be finite and > 0, got {val}")
        if not math.isfinite(self.c):
            raise ControlError(f"CBFParams: c must be finite, got {self.c}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0.0):
            raise ControlError(f"CBFParams: margin_m must be finite and >= 0, got {self.margin_m}")
        if not (self.horizon_s == 0.0 or MIN_HORIZON_S <= self.horizon_s < math.inf):
            raise ControlError(
                f"CBFParams: horizon_s must be 0 (none) or finite and >= {MIN_HORIZON_S}, "
                f"got {self.horizon_s}"
            )


@dataclass(frozen=True)
class CBFTerms:
    """The barrier's terms for one intruder.

    Attributes:
        d_m: horizontal range, m.
        theta_rad: azimuth of the intruder from the ownship, rad.
        alpha_rad: line of sight from the intruder to the ownship, theta + pi, rad.
        d_dot_mps: range rate, m/s.
        a: (2,) gain of u in d_ddot: [dimensionless, m/s] (per m/s^2 and per rad/s).
        b_mps2: d_ddot's drift, m/s^2.
        h: barrier value (<= 0 safe), units of d^n.
        row: (2,) the CBF row's coefficients k a.
        bound: the CBF row's lower bound lam h - n d^(n-1) d_dot - k b.
    """

    d_m: float
    theta_rad: float
    alpha_rad: float
    d_dot_mps: float
    a: np.ndarray
    b_mps2: float
    h: float
    row: np.ndarray
    bound: float


def relative_geometry(p_own_ne: np.ndarray, p_int_ne: np.ndarray) -> tuple[float, float]:
    """Range d (m) and azimuth theta (rad) of the intruder at p_int_ne (2,) from p_own_ne (2,)."""
    dn = float(p_int_ne[0] - p_own_ne[0])
    de = float(p_int_ne[1] - p_own_ne[1])
    return math.hypot(dn, de), math.atan2(de, dn)


def line_of_sight(theta_rad: float) -> float:
    """Return alpha = theta + pi, the direction from the intruder to the ownship, rad."""
    return theta_rad + math.pi


def range_rate(
    alpha_rad: float, v_own_mps: float, chi_own_rad: float, v_int_mps: float, chi_int_rad: float
) -> float:
    """d_dot = v_own cos(alpha - chi_own) - v_int cos(alpha - chi_int), m/s."""
    return v_own_mps * math.cos(alpha_rad - chi_own_rad) - v_int_mps * math.cos(
        alpha_rad - chi_int_rad
    )


def range_accel_terms(
    d_m: float,
    alpha_rad: float,
    v_own_mps: float,
    chi_own_rad: float,
    v_int_mps: float,
    chi_int_rad: float,
) -> tuple[np.ndarray, float]:
    """Return the affine form d_ddot = a . u + b: (a (2,), b m/s^2)."""
    s_own = math.sin(alpha_rad - chi_own_rad)
    a = np.array([math.cos(alpha_rad - chi_own_rad), v_own_mps * s_own])
    w = v_own_mps * s_own - v_int_mps * math.sin(alpha_rad - chi_int_rad)
    return a, w * w / d_m


def barrier(d_m: float, d_dot_mps: float, params: CBFParams) -> float:
    """Return h = c + d_thr^n - d^n - k d_dot (h <= 0 is safe)."""
    return params.c + params.d_thr_m**params.n - d_m**params.n - params.k * d_dot_mps


def barrier_rate(
    d_m: float, d_dot_mps: float, a: np.ndarray, b_mps2: float, u: np.ndarray, params: CBFParams
) -> float:
    """h_dot = -n d^(n-1) d_dot - k (a . u + b)."""
    d_ddot = float(a[0] * u[0] + a[1] * u[1]) + b_mps2
    return -params.n * d_m ** (params.n - 1.0) * d_dot_mps - params.k * d_ddot


def cbf_row(
    d_m: float, d_dot_mps: float, a: np.ndarray, b_mps2: float, params: CBFParams
) -> tuple[np.ndarray, float]:
    """Return the condition h_dot <= -lam h as row . u >= bound: (row (2,) = k a, bound)."""
    h = barrier(d_m, d_dot_mps, params)
    bound = params.lam * h - params.n * d_m ** (params.n - 1.0) * d_dot_mps - params.k * b_mps2
    return params.k * np.asarray(a, dtype=float), bound


def intruder_velocity(
    v_own_ne: np.ndarray, d_m: float, theta_rad: float, d_dot_mps: float, theta_dot_rad_s: float
) -> np.ndarray:
    """v_int (2,) m/s = v_own + d_dot [cos th, sin th] + d th_dot [-sin th, cos th]."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array(
        [
            v_own_ne[0] + d_dot_mps * c - d_m * theta_dot_rad_s * s,
            v_own_ne[1] + d_dot_mps * s + d_m * theta_dot_rad_s * c,
        ]
    )


def cbf_row_scalars(
    d_m: float,
    theta_rad: float,
    v_own_mps: float,
    chi_own_rad: float,
    v_int_n_mps: float,
    v_int_e_mps: float,
    params: CBFParams,
) -> tuple[float, float, float, float, float, float]:
    """Compute the barrier's scalars for one intruder with plain floats (the filter's hot path).

    Returns:
        (h, d_dot m/s, b m/s^2, row0, row1, bound): the CBF row is row0 u1 + row1 u2 >= bound.
    """
    v_int = math.hypot(v_int_n_mps, v_int_e_mps)
    chi_int = math.atan2(v_int_e_mps, v_int_n_mps)
    alpha = theta_rad + math.pi
    c_own, s_own = math.cos(alpha - chi_own_rad), math.sin(alpha - chi_own_rad)
    d_dot = v_own_mps * c_own - v_int * math.cos(alpha - chi_int)
    w = v_own_mps * s_own - v_int * math.sin(alpha - chi_int)
    b = w * w / d_m
    k, n = params.k, params.n
    h = params.c + params.d_thr_m**n - d_m**n - k * d_dot
    bound = params.lam * h - n * d_m ** (n - 1.0) * d_dot - k * b
    return h, d_dot, b, k * c_own, k * v_own_mps * s_own, bound


def cbf_terms(
    d_m: float,
    theta_rad: float,
    v_own_mps: float,
    chi_own_rad: float,
    v_int_ne: np.ndarray,
    params: CBFParams,
) -> CBFTerms:
    """Every term of the barrier for an intruder at (d, theta) flying v_int_ne (2,) m/s."""
    if not (math.isfinite(d_m) and d_m > 0.0):
        raise ControlError(f"cbf_terms: d_m must be finite and > 0, got {d_m}")
    v_int = math.hypot(float(v_int_ne[0]), float(v_int_ne[1]))
    chi_int = math.atan2(float(v_int_ne[1]), float(v_int_ne[0]))
    alpha = line_of_sight(theta_rad)
    d_dot = range_rate(alpha, v_own_mps, chi_own_rad, v_int, chi_int)
    a, b = range_accel_terms(d_m, alpha, v_own_mps, chi_own_rad, v_int, chi_int)
    row, bound = cbf_row(d_m, d_dot, a, b, params)
    return CBFTerms(
        d_m=d_m,
        theta_rad=theta_rad,
        alpha_rad=alpha,
        d_dot_mps=d_dot,
        a=a,
        b_mps2=b,
        h=barrier(d_m, d_dot, params),
        row=row,
        bound=bound,
    )
