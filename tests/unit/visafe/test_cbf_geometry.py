"""The CBF's geometry (visafe.control.cbf) proven against the simulated truth.

The truth: a unicycle ownship flown with a constant input u (position integrated with
Gauss-Legendre quadrature, exact to rounding over the tiny steps used here) and a
constant-velocity intruder. d, theta and h along that truth are differentiated by central
finite differences and compared with the closed forms of DESIGN.md section 5.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visafe.control import (
    CBFParams,
    ControlError,
    barrier,
    barrier_rate,
    cbf_row,
    cbf_terms,
    intruder_velocity,
    line_of_sight,
    range_accel_terms,
    range_rate,
    relative_geometry,
)
from visafe.control.cbf import cbf_row_scalars

_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)
EPS = 1e-3  # s, finite-difference step


class Truth:
    """Two aircraft: unicycle ownship under constant u, constant-velocity intruder."""

    def __init__(self, d, theta, v_own, chi_own, v_int, chi_int, u):
        self.p_int0 = d * np.array([math.cos(theta), math.sin(theta)])
        self.v_own, self.chi_own = v_own, chi_own
        self.v_int_ne = v_int * np.array([math.cos(chi_int), math.sin(chi_int)])
        self.u = np.asarray(u, dtype=float)

    def own_state(self, t):
        v = self.v_own + self.u[0] * t
        chi = self.chi_own + self.u[1] * t
        s = 0.5 * t * (_GL_X + 1.0)  # quadrature nodes on [0, t]
        vs = self.v_own + self.u[0] * s
        cs = self.chi_own + self.u[1] * s
        p = 0.5 * t * np.array([np.sum(_GL_W * vs * np.cos(cs)), np.sum(_GL_W * vs * np.sin(cs))])
        return p, v, chi

    def rel(self, t):
        p_own, v, chi = self.own_state(t)
        return relative_geometry(p_own, self.p_int0 + self.v_int_ne * t)

    def d(self, t):
        return self.rel(t)[0]

    def d_dot_formula(self, t):
        d, th = self.rel(t)
        _, v, chi = self.own_state(t)
        v_int = float(np.hypot(*self.v_int_ne))
        chi_int = math.atan2(self.v_int_ne[1], self.v_int_ne[0])
        return range_rate(line_of_sight(th), v, chi, v_int, chi_int)


def fd1(f, eps=EPS):
    return (f(eps) - f(-eps)) / (2 * eps)


def fd2(f, eps=EPS):
    return (f(eps) - 2 * f(0.0) + f(-eps)) / eps**2


# the paper's speeds: ownship about 10 m/s, intruders 0-30 m/s; ranges beyond 20 m
states = st.tuples(
    st.floats(20.0, 2000.0),  # d
    st.floats(-math.pi, math.pi),  # theta
    st.floats(1.0, 12.0),  # v_own
    st.floats(-math.pi, math.pi),  # chi_own
    st.floats(0.0, 35.0),  # v_int
    st.floats(-math.pi, math.pi),  # chi_int
    st.floats(-3.0, 3.0),  # u1 (m/s^2)
    st.floats(-0.6, 0.6),  # u2 (rad/s)
)


def terms_at(s):
    d, th, vo, co, vi, ci, u1, u2 = s
    alpha = line_of_sight(th)
    d_dot = range_rate(alpha, vo, co, vi, ci)
    a, b = range_accel_terms(d, alpha, vo, co, vi, ci)
    return d_dot, a, b, np.array([u1, u2])


def scale(s):
    """Magnitude of d_ddot's terms (v^2 / d): the tolerance scale."""
    d, _, vo, _, vi, _, u1, u2 = s
    return 1.0 + (vo + vi) ** 2 / d + abs(u1) + vo * abs(u2)


@settings(max_examples=100, deadline=None)
@given(states)
def test_d_dot_matches_finite_difference(s):
    truth = Truth(*s[:6], u=s[6:])
    d_dot, _, _, _ = terms_at(s)
    assert d_dot == pytest.approx(fd1(truth.d), abs=1e-5 * scale(s))  # seen: 2.3e-7 * scale


@settings(max_examples=100, deadline=None)
@given(states)
def test_d_ddot_is_affine_in_u_and_matches_finite_difference(s):
    truth = Truth(*s[:6], u=s[6:])
    _, a, b, u = terms_at(s)
    d_ddot_fd = fd2(truth.d)
    # second differences of d (up to 2 km) lose ~1e-16 d / eps^2 ~ 2e-7 to rounding
    assert float(a @ u) + b == pytest.approx(d_ddot_fd, abs=2e-5 * scale(s) + 1e-6)
    # and the same from differentiating the d_dot formula along the truth
    assert float(a @ u) + b == pytest.approx(fd1(truth.d_dot_formula), abs=1e-5 * scale(s))


@settings(max_examples=100, deadline=None)
@given(states, st.floats(5.0, 100.0))
def test_h_dot_matches_finite_difference(s, d_thr):
    params = CBFParams(d_thr_m=d_thr)
    truth = Truth(*s[:6], u=s[6:])
    d_dot, a, b, u = terms_at(s)

    def h_of_t(t):
        return barrier(truth.d(t), truth.d_dot_formula(t), params)

    h_dot = barrier_rate(s[0], d_dot, a, b, u, params)
    assert h_dot == pytest.approx(fd1(h_of_t), abs=1e-5 * scale(s))


@settings(max_examples=100, deadline=None)
@given(states)
def test_cbf_row_is_the_condition_h_dot_le_minus_lambda_h(s):
    params = CBFParams(d_thr_m=30.0)
    d = s[0]
    d_dot, a, b, u = terms_at(s)
    row, bound = cbf_row(d, d_dot, a, b, params)
    h = barrier(d, d_dot, params)
    h_dot = barrier_rate(d, d_dot, a, b, u, params)
    # row . u - bound = -(h_dot + lam h): the row holds exactly when h_dot <= -lam h
    assert float(row @ u) - bound == pytest.approx(-(h_dot + params.lam * h), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(states)
def test_scalar_hot_path_equals_the_composed_functions(s):
    d, th, vo, co, vi, ci, _, _ = s
    params = CBFParams(d_thr_m=25.0)
    v_int_ne = vi * np.array([math.cos(ci), math.sin(ci)])
    t = cbf_terms(d, th, vo, co, v_int_ne, params)
    h, d_dot, b, r0, r1, bound = cbf_row_scalars(d, th, vo, co, v_int_ne[0], v_int_ne[1], params)
    np.testing.assert_allclose(
        [h, d_dot, b, r0, r1, bound],
        [t.h, t.d_dot_mps, t.b_mps2, t.row[0], t.row[1], t.bound],
        rtol=1e-12,
        atol=1e-12,
    )
    assert t.alpha_rad == pytest.approx(th + math.pi)


@settings(max_examples=100, deadline=None)
@given(states)
def test_intruder_velocity_from_track_quantities(s):
    d, th, vo, co, vi, ci, _, _ = s
    truth = Truth(d, th, vo, co, vi, ci, u=(0.0, 0.0))
    d_dot = fd1(truth.d)
    th_dot = fd1(lambda t: math.remainder(truth.rel(t)[1] - th, 2 * math.pi))
    v_own_ne = vo * np.array([math.cos(co), math.sin(co)])
    v_int = intruder_velocity(v_own_ne, d, th, d_dot, th_dot)
    np.testing.assert_allclose(v_int, truth.v_int_ne, atol=1e-5 * (1 + vo + vi))


def test_params_defaults_and_validation():
    p = CBFParams()
    assert (p.k, p.c, p.n, p.lam) == (0.2, 0.01, 0.3, 0.2)
    for bad in ({"k": 0.0}, {"n": -1.0}, {"lam": math.nan}, {"d_thr_m": 0.0}, {"c": math.inf}):
        with pytest.raises(ControlError, match=next(iter(bad))):
            CBFParams(**bad)
    with pytest.raises(ControlError, match="d_m"):
        cbf_terms(0.0, 0.0, 10.0, 0.0, np.zeros(2), p)


def test_barrier_sign_convention():
    p = CBFParams(d_thr_m=30.0)
    assert barrier(1000.0, 0.0, p) < 0.0  # far and not closing: safe
    assert barrier(20.0, 0.0, p) > 0.0  # inside d_thr: unsafe
    assert barrier(300.0, -40.0, p) > 0.0  # closing at 40 m/s from 300 m: unsafe
    # equilibrium at zero range rate: d^n = d_thr^n + c
    d_eq = (p.d_thr_m**p.n + p.c) ** (1 / p.n)
    assert barrier(d_eq, 0.0, p) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------
# The paper's printed signs. DESIGN.md section 5 names the slips: the b term /
# the sign of d_dot, and the North component of the intruder velocity. Each variant below
# flips one of those signs exactly where the printed equations differ from the geometry;
# each must FAIL the same finite-difference checks the corrected equations pass.


def _paper_d_dot(alpha, vo, co, vi, ci):
    return vi * math.cos(alpha - ci) - vo * math.cos(alpha - co)


def _paper_b(d, alpha, vo, co, vi, ci):
    w = vo * math.sin(alpha - co) - vi * math.sin(alpha - ci)
    return -w * w / d


def _paper_v_int(v_own_ne, d, th, d_dot, th_dot):
    c, s = math.cos(th), math.sin(th)
    return np.array(
        [v_own_ne[0] + d_dot * c + d * th_dot * s, v_own_ne[1] + d_dot * s + d * th_dot * c]
    )


def _random_states(n=200, seed=4):
    rng = np.random.default_rng(seed)
    lo = np.array([20.0, -math.pi, 1.0, -math.pi, 0.0, -math.pi, -3.0, -0.6])
    hi = np.array([2000.0, math.pi, 12.0, math.pi, 35.0, math.pi, 3.0, 0.6])
    return [tuple(lo + (hi - lo) * rng.random(8)) for _ in range(n)]


def test_paper_printed_signs_fail_the_finite_difference_checks():
    err_ok = {"d_dot": 0.0, "b": 0.0, "v_int": 0.0}
    err_paper = {"d_dot": 0.0, "b": 0.0, "v_int": 0.0}
    for s in _random_states():
        d, th, vo, co, vi, ci, u1, u2 = s
        alpha = th + math.pi
        truth = Truth(*s[:6], u=s[6:])
        # d_dot
        fd = fd1(truth.d)
        err_ok["d_dot"] = max(err_ok["d_dot"], abs(range_rate(alpha, vo, co, vi, ci) - fd))
        err_paper["d_dot"] = max(err_paper["d_dot"], abs(_paper_d_dot(alpha, vo, co, vi, ci) - fd))
        # b (drift of d_ddot)
        a, b = range_accel_terms(d, alpha, vo, co, vi, ci)
        fd = fd1(truth.d_dot_formula)
        aterm = a[0] * u1 + a[1] * u2
        err_ok["b"] = max(err_ok["b"], abs(aterm + b - fd) / scale(s))
        err_paper["b"] = max(
            err_paper["b"], abs(aterm + _paper_b(d, alpha, vo, co, vi, ci) - fd) / scale(s)
        )
        # intruder velocity from track quantities (u = 0)
        tr0 = Truth(*s[:6], u=(0.0, 0.0))
        dd = fd1(tr0.d)
        thd = fd1(lambda t, tr0=tr0, th=th: math.remainder(tr0.rel(t)[1] - th, 2 * math.pi))
        v_own_ne = vo * np.array([math.cos(co), math.sin(co)])
        err_ok["v_int"] = max(
            err_ok["v_int"],
            np.abs(intruder_velocity(v_own_ne, d, th, dd, thd) - tr0.v_int_ne).max(),
        )
        err_paper["v_int"] = max(
            err_paper["v_int"], np.abs(_paper_v_int(v_own_ne, d, th, dd, thd) - tr0.v_int_ne).max()
        )
    for key in err_ok:
        assert err_ok[key] < 1e-4, (key, err_ok[key])
        assert err_paper[key] > 1e-1, (key, err_paper[key])  # the printed variant is wrong
