"""The backup-manoeuvre barrier (visafe.control.backup_cbf) against the simulated truth.

Truths used here: the backup manoeuvre flown by a fine Euler-midpoint integration (its closest
approach is H + d_thr); a unicycle ownship under a constant input u (Gauss-Legendre quadrature,
as in test_cbf_geometry) along which H is differentiated by central finite differences; and
the filter in closed loop against constant-velocity intruders.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from visafe.control import ActuationLimits, CBFParams, ControlError, NominalController, SafetyFilter
from visafe.control.backup_cbf import (
    backup_input,
    backup_row_scalars,
    closest_backup,
    own_displacement,
    wrap_turn,
)
from visafe.types import IntruderEstimate, Odometry

LIMITS = ActuationLimits()
LAM, D_THR = 0.2, 30.0
_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)
EPS = 1e-3  # s, finite-difference step along the truth

# the paper's speeds: ownship 1-10.15 m/s, intruders 0-35 m/s, ranges 40 m - 1.5 km
states = st.tuples(
    st.floats(40.0, 1500.0),  # d
    st.floats(-math.pi, math.pi),  # theta
    st.floats(1.0, 10.15),  # v_own
    st.floats(-math.pi, math.pi),  # chi_own
    st.floats(0.0, 35.0),  # v_int
    st.floats(-math.pi, math.pi),  # chi_int
)


def _v_int(s):
    return s[4] * math.cos(s[5]), s[4] * math.sin(s[5])


def fly_backup(d, th, v, chi, vin, vie, chi_esc, dt=5e-3, t_end=None):
    """Least range of the backup toward chi_esc (None: hold) by midpoint integration, m."""
    om = LIMITS.chi_dot_limit(v)
    p = np.array([d * math.cos(th), d * math.sin(th)])
    vi = np.array([vin, vie])
    if t_end is None:
        t_end = 2.0 * (d + 200.0) / max(1.0, float(np.hypot(*(vi - v)))) + 2 * math.pi / om
    best, c = float(np.hypot(*p)), chi
    for _ in range(int(t_end / dt)):
        step = 0.0
        if chi_esc is not None:
            step = max(-om * dt, min(om * dt, wrap_turn(chi_esc - c)))
        cm = c + 0.5 * step
        p = p + vi * dt - v * dt * np.array([math.cos(cm), math.sin(cm)])
        c += step
        best = min(best, float(np.hypot(*p)))
    return best


@settings(max_examples=20, deadline=None)
@given(states)
def test_closest_approach_is_that_of_the_flown_backup(s):
    d, th, v, chi = s[:4]
    vin, vie = _v_int(s)
    d_min, tau, chi_esc = closest_backup(d, th, v, chi, vin, vie, LIMITS.chi_dot_limit(v))
    assert tau >= 0.0
    assert d_min == pytest.approx(fly_backup(d, th, v, chi, vin, vie, chi_esc, dt=1e-2), abs=0.05)
    # and the displacement at tau* reproduces it
    pn, pe = own_displacement(tau, v, chi, chi_esc, LIMITS.chi_dot_limit(v))
    rn, re = d * math.cos(th) + vin * tau - pn, d * math.sin(th) + vie * tau - pe
    assert math.hypot(rn, re) == pytest.approx(d_min, rel=1e-9, abs=1e-9)


def test_best_backup_beats_every_single_escape_course():
    rng = np.random.default_rng(3)
    for _ in range(3):
        d, th, v, chi = rng.uniform(80, 600), rng.uniform(-3, 3), rng.uniform(2, 10), 0.0
        vi = rng.uniform(0, 35) * np.array([-1.0, rng.uniform(-0.5, 0.5)])
        d_min, _, _ = closest_backup(d, th, v, chi, vi[0], vi[1], LIMITS.chi_dot_limit(v))
        for esc in (None, *np.radians(np.arange(0, 360, 30)) + math.atan2(vi[1], vi[0])):
            flown = fly_backup(d, th, v, chi, vi[0], vi[1], esc, dt=1e-2)
            assert d_min >= flown - 0.1


class Truth:
    """Unicycle ownship under a constant input u, constant-velocity intruder."""

    def __init__(self, s, u):
        self.d0, self.th0, self.v0, self.chi0 = s[:4]
        self.vi = np.array(_v_int(s))
        self.u = np.asarray(u, dtype=float)

    def state(self, t):
        """(d, theta, v, chi) at time t."""
        s = 0.5 * t * (_GL_X + 1.0)
        vs, cs = self.v0 + self.u[0] * s, self.chi0 + self.u[1] * s
        p_own = 0.5 * t * np.array([np.sum(_GL_W * vs * np.cos(cs)), np.sum(_GL_W * vs * np.sin(cs))])
        rel = self.d0 * np.array([math.cos(self.th0), math.sin(self.th0)]) + self.vi * t - p_own
        return (float(np.hypot(*rel)), math.atan2(rel[1], rel[0]),
                self.v0 + self.u[0] * t, self.chi0 + self.u[1] * t)

    def h(self, t):
        d, th, v, chi = self.state(t)
        return backup_row_scalars(d, th, v, chi, *self.vi, LAM, D_THR, LIMITS)


@settings(max_examples=100, deadline=None)
@given(states, st.floats(-2.5, 2.5), st.floats(-0.28, 0.28))
def test_h_dot_matches_finite_difference(s, u1, u2):
    truth = Truth(s, (u1, u2))
    h0, r0, r1, bound, tau, esc = truth.h(0.0)
    step = EPS
    hp, hm = truth.h(step), truth.h(-step)
    if abs(hp[4] - hm[4]) > 0.01:
        # the minimiser races along tau (e.g. tau* ~ 0.08 s moving 20 s per s): h bends sharply
        # and a 1 ms central difference is off by ~1 %; a finer step resolves it
        step = EPS / 100.0
        hp, hm = truth.h(step), truth.h(-step)
    # h = max of pieces: differentiable where the active backup (and its phase) stays the same
    assume(hp[5] == esc and hm[5] == esc)
    if esc is not None:  # and turns the same way (a half turn is a tie of left and right)
        turns = {wrap_turn(esc - s[3] - k * u2 * step) >= 0.0 for k in (-1, 0, 1)}
        assume(len(turns) == 1)
    t1 = 0.0 if esc is None else abs(wrap_turn(esc - s[3])) / LIMITS.chi_dot_limit(s[2])
    assume(abs(tau - t1) > 0.05 and tau > 0.05)  # no phase switch of tau* within the step
    # a backup flying parallel to the intruder at nearly its speed has its closest approach at
    # tau* -> infinity, where the minimiser is ill-conditioned (a known limitation, BARRIERS.md)
    assume(tau < 600.0)
    assume(not 3.5 < s[2] < 3.65)  # Omega(v)'s kink (a_lat / v = chi_dot_max) is not in the step
    h_dot_fd = (hp[0] - hm[0]) / (2 * step)
    # h = -H: h_dot = -(L_f H + L_g H u) = -(row . u) - (lam h - bound)
    h_dot = -(r0 * u1 + r1 * u2) - (LAM * h0 - bound)
    # central differences: O(EPS^2) truncation, relative to the size of h_dot (up to ~1e3 when
    # tau* is long and the turn moves the far end of the backup a lot)
    assert h_dot == pytest.approx(h_dot_fd, abs=1e-4 * (1.0 + s[4] + s[2]) + 1e-5 * abs(h_dot_fd))


@settings(max_examples=100, deadline=None)
@given(states)
def test_backup_input_satisfies_the_row_wherever_h_le_0(s):
    """The flow property: u_b keeps dH/dt >= 0, so row . u_b >= bound whenever h <= 0."""
    d, th, v, chi = s[:4]
    vin, vie = _v_int(s)
    h, r0, r1, bound, tau, esc = backup_row_scalars(d, th, v, chi, vin, vie, LAM, D_THR, LIMITS)
    u_b = backup_input(v, chi, esc, LIMITS)
    lo, hi, w = LIMITS.box_scalars(v)
    assert lo <= u_b[0] <= hi and abs(u_b[1]) <= w + 1e-15  # inside the box
    margin = r0 * u_b[0] + r1 * u_b[1] - bound  # = dH/dt along u_b + lam H
    scale = 1e-6 * (1.0 + s[4] + v) * (1.0 + tau)
    assert margin + LAM * h >= -scale  # dH/dt along the backup >= 0 (0 where tau* > 0)
    if h <= 0.0:
        assert margin >= -scale


def _odo(v, chi, t=0.0):
    vo = v * np.array([math.cos(chi), math.sin(chi)])
    return Odometry(t, np.array([0.0, 0.0, -30.0]), np.array([*vo, 0.0]),
                    np.array([0.0, 0.0, chi]), np.zeros(3))


def _estimate(d, th, v, chi, vi, t=0.0):
    vo = v * np.array([math.cos(chi), math.sin(chi)])
    rel = d * np.array([math.cos(th), math.sin(th)])
    vr = np.asarray(vi) - vo
    return IntruderEstimate(1, t, d, th, float(rel @ vr) / d,
                            float(rel[0] * vr[1] - rel[1] * vr[0]) / d**2,
                            np.asarray(vi, dtype=float), math.atan2(vi[1], vi[0]))


@settings(max_examples=150, deadline=None)
@given(states, st.floats(-3.0, 3.0), st.floats(-1.0, 1.0))
def test_qp_is_feasible_wherever_h_le_0(s, n0, n1):
    d, th, v, chi = s[:4]
    vi = _v_int(s)
    filt = SafetyFilter(CBFParams(d_thr_m=D_THR, lam=LAM), LIMITS, variant="backup")
    res = filt.certify([_estimate(d, th, v, chi, vi)], _odo(v, chi), np.array([n0, n1]))
    if res.h_max <= 0.0:
        assert res.feasible, res
        assert res.margin[0] >= -1e-6
        assert res.slack[0] == 0.0


def test_variant_is_validated():
    with pytest.raises(ControlError, match="variant must be one of paper, backup"):
        SafetyFilter(variant="stopping")
    assert SafetyFilter().variant == "paper"


# ------------------------------------------------------------------ closed loop


def fly(v_int, chi_int, offset_m, d0, variant, dt=0.02, v_own=10.0):
    """Unicycle ownship north at v_own (PD on the route) filtered by the CBF at 50 Hz against a
    constant-velocity intruder whose straight track passes offset_m from the ownship's, d0
    metres away at the start; truth perception. Returns (d_min, h_max, feasible steps, all
    steps, feasible while h <= 0)."""
    vi = v_int * np.array([math.cos(chi_int), math.sin(chi_int)])
    vrel = vi - np.array([v_own, 0.0])
    e = vrel / float(np.hypot(*vrel))
    p_int = -e * d0 + np.array([-e[1], e[0]]) * offset_m
    p_own, v, chi, t = np.zeros(2), v_own, 0.0, 0.0
    filt = SafetyFilter(CBFParams(d_thr_m=D_THR), LIMITS, variant=variant)
    nom = NominalController(0.0, v_own, LIMITS)
    d_min, h_max, n_ok, n, ok_safe = math.inf, -math.inf, 0, 0, True
    for _ in range(int((d0 / float(np.hypot(*vrel)) + 30.0) / dt)):
        rel = p_int - p_own
        est = _estimate(float(np.hypot(*rel)), math.atan2(rel[1], rel[0]), v, chi, vi, t)
        o = Odometry(t, np.array([*p_own, -30.0]),
                     np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
                     np.array([0.0, 0.0, chi]), np.zeros(3))
        res = filt.certify([est], o, nom.command(o))
        d_min, h_max = min(d_min, est.d_m), max(h_max, res.h_max)
        n_ok += res.feasible
        n += 1
        ok_safe &= res.feasible or res.h_max > 0.0
        u = res.u_safe
        chi_m, v_m = chi + 0.5 * u[1] * dt, v + 0.5 * u[0] * dt
        p_own = p_own + v_m * dt * np.array([math.cos(chi_m), math.sin(chi_m)])
        v, chi, p_int, t = v + u[0] * dt, chi + u[1] * dt, p_int + vi * dt, t + dt
    return d_min, h_max, n_ok, n, ok_safe


# (intruder speed m/s, course rad, CPA offset m, start range m): ownship 10 m/s north; the
# paper's barrier goes infeasible in the fast ones (E4-like head-on, a fast overtake)
HARD = {
    "head-on 30 m/s from 525 m (E4)": (30.0, math.pi, 5.0, 525.0),
    "head-on 35 m/s from 400 m": (35.0, math.pi, 0.0, 400.0),
    "overtaken by 35 m/s from behind": (35.0, 0.0, 3.0, 300.0),
    "crossing 30 m/s from the right": (30.0, -math.pi / 2, 0.0, 400.0),
    "head-on 10 m/s (E1)": (10.0, math.pi, 0.0, 287.0),
}


@pytest.mark.parametrize("case", list(HARD))
def test_backup_filter_keeps_separation_and_stays_feasible(case):
    d_min, h_max, n_ok, n, ok_safe = fly(*HARD[case], variant="backup")
    assert n_ok == n, f"{case}: {n - n_ok} infeasible steps"
    assert d_min >= D_THR - 0.5, f"{case}: d_min {d_min:.2f} m"  # 50 Hz sampling of the row
    assert h_max <= 0.5


def test_paper_filter_goes_infeasible_where_the_backup_filter_does_not():
    _, _, n_ok, n, _ = fly(*HARD["head-on 30 m/s from 525 m (E4)"], variant="paper")
    assert n_ok < n  # the paper's barrier starts on its slack here


# ------------------------------------------------------------------ margin and horizon


@settings(max_examples=50, deadline=None)
@given(states, st.floats(0.5, 20.0))
def test_margin_raises_h_by_itself_and_keeps_the_row(s, margin):
    d, th, v, chi = s[:4]
    vin, vie = _v_int(s)
    a = backup_row_scalars(d, th, v, chi, vin, vie, LAM, D_THR, LIMITS)
    b = backup_row_scalars(d, th, v, chi, vin, vie, LAM, D_THR + margin, LIMITS)
    assert b[0] == pytest.approx(a[0] + margin, abs=1e-9)
    assert b[1:3] == a[1:3] and b[4:] == a[4:]
    assert b[3] == pytest.approx(a[3] + LAM * margin, abs=1e-9)  # bound = lam h - L_f H
    # the filter's margin_m is that shift of d_thr
    est, odo, u_nom = [_estimate(d, th, v, chi, (vin, vie))], _odo(v, chi), np.array([0.3, -0.1])
    with_margin = SafetyFilter(CBFParams(d_thr_m=D_THR, lam=LAM, margin_m=margin), LIMITS,
                               variant="backup").certify(est, odo, u_nom)
    shifted = SafetyFilter(CBFParams(d_thr_m=D_THR + margin, lam=LAM), LIMITS,
                           variant="backup").certify(est, odo, u_nom)
    assert np.array_equal(with_margin.u_safe, shifted.u_safe)
    assert np.array_equal(with_margin.h, shifted.h)


def test_paper_barrier_ignores_margin_and_horizon():
    est, odo = [_estimate(200.0, 0.05, 10.0, 0.0, (-10.0, 0.0))], _odo(10.0, 0.0)
    u_nom = np.array([0.0, 0.0])
    plain = SafetyFilter(CBFParams(d_thr_m=D_THR)).certify(est, odo, u_nom)
    other = SafetyFilter(CBFParams(d_thr_m=D_THR, margin_m=7.0, horizon_s=60.0)).certify(
        est, odo, u_nom)
    for name in ("u_safe", "h", "cbf_row", "cbf_bound", "slack"):
        assert np.array_equal(getattr(plain, name), getattr(other, name)), name


@pytest.mark.parametrize("bad", [{"margin_m": -1.0}, {"margin_m": math.nan},
                                 {"horizon_s": 10.0}, {"horizon_s": math.inf}])
def test_cbf_params_refuse_bad_margin_and_horizon(bad):
    with pytest.raises(ControlError, match=next(iter(bad))):
        CBFParams(**bad)


def test_horizon_bounds_the_closest_approach_of_parallel_flight():
    # an intruder 227 m behind, on the ownship's course, 0.4 mm/s faster: holding the course,
    # the closest approach (225 m) comes after 15,600 s; the horizon puts it at 60 s
    v, vi, ci = 4.5718, 4.5722, 3.6e-4
    args = (226.87, 3.0128, v, 0.0, vi * math.cos(ci), vi * math.sin(ci), LIMITS.chi_dot_limit(v))
    d_inf, tau_inf, esc_inf = closest_backup(*args)
    d_h, tau_h, esc_h = closest_backup(*args, horizon_s=60.0)
    assert tau_inf > 1e4 and esc_inf is None
    assert 0.0 < tau_h <= 60.0 and d_h >= d_inf
    # the range at tau_h along the chosen backup is the minimum reported
    pn, pe = own_displacement(tau_h, v, 0.0, esc_h, LIMITS.chi_dot_limit(v))
    rn = 226.87 * math.cos(3.0128) + args[4] * tau_h - pn
    re = 226.87 * math.sin(3.0128) + args[5] * tau_h - pe
    assert math.hypot(rn, re) == pytest.approx(d_h, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(states)
def test_a_horizon_beyond_tau_star_changes_nothing(s):
    d, th, v, chi = s[:4]
    vin, vie = _v_int(s)
    a = backup_row_scalars(d, th, v, chi, vin, vie, LAM, D_THR, LIMITS)
    assume(a[4] < 250.0)
    # every backup's straight part closes within the horizon too, or it opens: the search
    # over [0, 1e4 s] finds the same minimum
    b = backup_row_scalars(d, th, v, chi, vin, vie, LAM, D_THR, LIMITS, horizon_s=1e4)
    assume(b[4] < 250.0)
    assert b[0] == pytest.approx(a[0], abs=1e-9) and b[5] == a[5]
    assert b[1:4] == pytest.approx(a[1:4], rel=1e-9, abs=1e-9)


# near-parallel flight: intruder course within 20 deg of the ownship's, speed within 1.5 m/s
parallel = st.tuples(
    st.floats(60.0, 400.0), st.floats(-math.pi, math.pi), st.floats(3.8, 10.15),
    st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-0.35, 0.35),
)


@settings(max_examples=100, deadline=None)
@given(parallel, st.floats(-2.5, 2.5), st.floats(-0.28, 0.28))
def test_h_dot_matches_finite_difference_with_a_horizon(p, u1, u2):
    d, th, v, chi, dv, dchi = p
    s = (d, th, v, chi, max(0.0, v + dv), chi + dchi)
    horizon = 40.0

    def h_at(t):
        dd, tt, vv, cc = truth.state(t)
        return backup_row_scalars(dd, tt, vv, cc, *truth.vi, LAM, D_THR, LIMITS,
                                  horizon_s=horizon)

    truth = Truth(s, (u1, u2))
    h0, r0, r1, bound, tau, esc = h_at(0.0)
    hp, hm = h_at(EPS), h_at(-EPS)
    assume(hp[5] == esc and hm[5] == esc)
    # the closest approach may sit at two places of one backup with equal ranges (the horizon
    # and early on the arc), or at a nearly flat minimum whose place races along tau: there h
    # has a kink or a sharp bend within the step and a central difference says nothing
    assume(abs(hp[4] - hm[4]) < 0.01)
    if esc is not None:
        turns = {wrap_turn(esc - s[3] - k * u2 * EPS) >= 0.0 for k in (-1, 0, 1)}
        assume(len(turns) == 1)
    t1 = 0.0 if esc is None else abs(wrap_turn(esc - s[3])) / LIMITS.chi_dot_limit(s[2])
    assume(abs(tau - t1) > 0.05 and tau > 0.05)
    assert tau <= horizon + 1e-9
    h_dot_fd = (hp[0] - hm[0]) / (2 * EPS)
    h_dot = -(r0 * u1 + r1 * u2) - (LAM * h0 - bound)
    assert h_dot == pytest.approx(h_dot_fd, abs=1e-4 * (1.0 + s[4] + s[2]) + 1e-5 * abs(h_dot_fd))


def test_nonfinite_coasted_estimate_fails_safe():
    # a coasted track whose numbers went NaN (odometry lost mid-coast) is not certified
    # against: the filter brakes and holds course and says so
    filt = SafetyFilter(CBFParams(d_thr_m=D_THR, margin_m=3.0, horizon_s=120.0), LIMITS,
                        variant="backup")
    est = _estimate(60.0, 1.2, 10.0, 0.0, (5.0, 0.0))
    bad = IntruderEstimate(est.track_id, est.time_s, math.nan, est.theta_rad, est.d_dot_mps,
                           est.theta_dot_rad_s, est.v_int_ne, est.chi_int_rad)
    res = filt.certify([bad], _odo(10.0, 0.0), np.array([0.5, 0.1]))
    assert res.status == "fail_safe:nonfinite_estimate" and res.active
    assert res.u_safe[1] == 0.0 and res.u_safe[0] == LIMITS.box_scalars(10.0)[0]


@pytest.mark.parametrize("u", [(0.0, 0.0), (0.5, 0.05), (-1.0, -0.1), (2.0, 0.2)])
def test_h_dot_matches_finite_difference_where_the_horizon_binds(u):
    # an intruder 339 m behind, 0.85 m/s faster, on nearly the ownship's course: the best
    # backup turns onto the intruder's course and its closest approach lies beyond the
    # horizon, so the minimiser sits at the horizon, and the row is the derivative of the
    # range there (Danskin at the interval's end)
    horizon = 60.0
    truth = Truth((338.6, 3.058, 4.56, 0.0, 5.41, -0.083), u)

    def h_at(t):
        dd, tt, vv, cc = truth.state(t)
        return backup_row_scalars(dd, tt, vv, cc, *truth.vi, LAM, D_THR, LIMITS,
                                  horizon_s=horizon)

    h0, r0, r1, bound, tau, esc = h_at(0.0)
    hp, hm = h_at(EPS), h_at(-EPS)
    assert tau == pytest.approx(horizon) and hp[5] == esc == hm[5]
    h_dot_fd = (hp[0] - hm[0]) / (2 * EPS)
    h_dot = -(r0 * u[0] + r1 * u[1]) - (LAM * h0 - bound)
    assert esc is not None
    assert h_dot == pytest.approx(h_dot_fd, abs=1e-4 * (1.0 + 5.41 + 4.56) + 1e-5 * abs(h_dot_fd))
