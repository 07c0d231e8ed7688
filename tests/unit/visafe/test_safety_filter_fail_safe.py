"""SafetyFilter on bad numbers and degenerate geometry: it fails to the safe side and says so.

Non-finite estimates or odometry, a range at or below MIN_RANGE_M, a CBF row of zero norm,
u_nom outside the box without an intruder, and answers that do not depend on the warm-start
history of the shared OSQP problems.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visafe.control import ActuationLimits, CBFParams, NominalController, SafetyFilter
from visafe.control.safety_filter import (
    FAIL_SAFE_NONFINITE_ESTIMATE,
    FAIL_SAFE_NONFINITE_ODOMETRY,
    FAIL_SAFE_RANGE_BELOW_MIN,
    MIN_RANGE_M,
)
from visafe.types import IntruderEstimate, Odometry

INF, NAN = math.inf, math.nan


def odo(v=10.0, chi=0.0, t=0.0, **replace):
    o = Odometry(
        time_s=t,
        p_ned=np.array([0.0, 0.0, -30.0]),
        v_ned=np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
        euler_rad=np.array([0.0, -0.1, chi]),
        omega_body=np.zeros(3),
    )
    return dataclasses.replace(o, **replace) if replace else o


def head_on(theta=0.0, d=40.0, v_int=(-20.0, 0.0), **replace):
    """The head-on intruder at 40 m closing at 30 m/s: the filter must act (relaxed)."""
    e = IntruderEstimate(1, 0.0, d, theta, -30.0, 0.0, np.array(v_int, float), math.pi)
    return dataclasses.replace(e, **replace) if replace else e


@pytest.fixture
def filt():
    return SafetyFilter()


def braking(f: SafetyFilter, v: float) -> np.ndarray:
    """The fail-safe command at ground speed v: the box's least v_dot, no course change."""
    lo, _, _ = f.limits.box_scalars(v)
    return np.array([lo, 0.0])


# ------------------------------------------------------------------ non-finite estimates


def test_the_finite_head_on_case_is_relaxed(filt):
    res = filt.certify([head_on()], odo(), np.array([1.0, 0.0]))
    assert res.status == "relaxed" and res.active and not res.feasible
    np.testing.assert_allclose(res.u_safe, [-2.5, 0.0], atol=1e-6)


ESTIMATE_FAULTS = {
    "theta nan": {"theta_rad": NAN},
    "theta inf": {"theta_rad": INF},
    "d nan": {"d_m": NAN},
    "d inf": {"d_m": INF},
    "v_int nan": {"v_int_ne": np.array([NAN, 0.0])},
    "v_int inf": {"v_int_ne": np.array([-20.0, -INF])},
    "d_dot nan": {"d_dot_mps": NAN},
    "theta_dot inf": {"theta_dot_rad_s": INF},
    "chi_int nan": {"chi_int_rad": NAN},
    "dz nan": {"dz_m": NAN},
    "time nan": {"time_s": NAN},
    "time -inf": {"time_s": -INF},
}


@pytest.mark.parametrize("case", list(ESTIMATE_FAULTS))
def test_nonfinite_estimate_fails_safe(filt, case):
    res = filt.certify([head_on(**ESTIMATE_FAULTS[case])], odo(), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ESTIMATE
    assert res.active and res.feasible
    assert np.array_equal(res.u_safe, braking(filt, 10.0))  # [-2.5, 0]
    assert res.track_ids == () and res.h.shape == (0,) and math.isnan(res.h_max)
    assert np.all(np.isfinite(res.u_safe))


def test_nonfinite_unconfirmed_estimate_fails_safe_too(filt):
    """A non-finite number anywhere means the fusion upstream is broken: confirmed or not."""
    res = filt.certify([head_on(theta_rad=NAN, confirmed=False)], odo(), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ESTIMATE
    assert np.array_equal(res.u_safe, braking(filt, 10.0))


def test_estimate_whose_row_overflows_fails_safe(filt):
    """Finite but absurd numbers whose CBF row is not finite (b = w^2 / d overflows)."""
    res = filt.certify([head_on(v_int=(-1e200, 1e200))], odo(), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ESTIMATE
    assert np.array_equal(res.u_safe, braking(filt, 10.0))


def test_fail_safe_still_certifies_against_the_finite_intruders(filt):
    """One broken track, one good one: brake-and-hold is the target, projected onto the good
    track's CBF row (the exact QP with u_nom replaced by the fail-safe command)."""
    good = IntruderEstimate(
        2, 0.0, 45.0, math.pi / 2, -10.0, 0.0, np.array([0.0, -10.0]), -math.pi / 2
    )  # crossing from the right (east), 45 m, closing at 10 m/s
    bad = head_on(theta_rad=NAN)
    res = filt.certify([bad, good], odo(), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ESTIMATE and res.active
    assert res.track_ids == (2,)
    lo, hi = filt.limits.box(10.0)
    alone = SafetyFilter().solve_qp(res.cbf_row, res.cbf_bound, braking(filt, 10.0), lo, hi)
    assert alone.status != "inactive"  # braking alone would violate the good row: a turn
    np.testing.assert_allclose(res.u_safe, alone.u_safe, atol=1e-7)
    assert res.feasible == alone.feasible
    if res.feasible:
        assert res.margin[0] >= -1e-7


# ------------------------------------------------------------------ non-finite odometry


ODOMETRY_FAULTS = {
    "v nan": ({"v_ned": np.array([NAN, 0.0, 0.0])}, None),
    "v inf": ({"v_ned": np.array([10.0, INF, 0.0])}, None),
    "vd nan": ({"v_ned": np.array([10.0, 0.0, NAN])}, 10.0),
    "p nan": ({"p_ned": np.array([0.0, NAN, -30.0])}, 10.0),
    "yaw nan": ({"euler_rad": np.array([0.0, 0.0, NAN])}, 10.0),
    "omega inf": ({"omega_body": np.array([0.0, INF, 0.0])}, 10.0),
    "time nan": ({"time_s": NAN}, 10.0),
}


@pytest.mark.parametrize("case", list(ODOMETRY_FAULTS))
@pytest.mark.parametrize("with_intruder", [True, False])
def test_nonfinite_odometry_fails_safe(filt, case, with_intruder):
    """Broken odometry: no row can be trusted. Brake as hard as the box allows at the
    measured speed (its most negative v_dot at any speed when the speed itself is broken)."""
    fields, speed = ODOMETRY_FAULTS[case]
    ests = [head_on()] if with_intruder else []
    res = filt.certify(ests, odo(**fields), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ODOMETRY
    assert res.active and res.track_ids == ()
    expected = braking(filt, speed) if speed is not None else [filt.limits.v_dot_min_mps2, 0.0]
    assert np.array_equal(res.u_safe, expected)


def test_nominal_controller_on_nan_odometry_does_not_crash_the_filter(filt):
    """The nominal PD turns NaN odometry into a NaN u_nom; the filter still fails safe."""
    o = odo(v_ned=np.array([NAN, NAN, 0.0]))
    u_nom = NominalController(0.0, 10.0, filt.limits).command(o)
    assert not np.all(np.isfinite(u_nom))
    res = filt.certify([head_on()], o, u_nom)
    assert res.status == FAIL_SAFE_NONFINITE_ODOMETRY
    assert np.array_equal(res.u_safe, [filt.limits.v_dot_min_mps2, 0.0])


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["d_m", "theta_rad", "d_dot_mps", "theta_dot_rad_s", "chi_int_rad",
                     "dz_m", "time_s", "v_int_n", "v_int_e", "odo_v", "odo_p", "odo_t"]),
    st.sampled_from([NAN, INF, -INF]),
    st.floats(30.0, 400.0),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-4.0, 4.0), st.floats(-1.5, 1.5)),
)
def test_no_nonfinite_number_is_ever_inactive(where, bad, d, theta, u0):
    f = SafetyFilter()
    est, o = head_on(theta=theta, d=d), odo()
    if where == "v_int_n":
        est = dataclasses.replace(est, v_int_ne=np.array([bad, 0.0]))
    elif where == "v_int_e":
        est = dataclasses.replace(est, v_int_ne=np.array([-20.0, bad]))
    elif where == "odo_v":
        o = odo(v_ned=np.array([10.0, bad, 0.0]))
    elif where == "odo_p":
        o = odo(p_ned=np.array([bad, 0.0, -30.0]))
    elif where == "odo_t":
        o = odo(time_s=bad)
    else:
        est = dataclasses.replace(est, **{where: bad})
    res = f.certify([est], o, np.array(u0))
    assert res.status.startswith("fail_safe:") and res.active
    assert np.all(np.isfinite(res.u_safe))
    assert res.u_safe[1] == 0.0 and res.u_safe[0] < 0.0


# ------------------------------------------------------------------ range at or below the minimum


@pytest.mark.parametrize("d", [0.0, -0.0, -5.0, 1e-4, 0.999 * MIN_RANGE_M, -INF])
def test_range_at_or_below_the_minimum_is_the_maximum_threat(filt, d):
    res = filt.certify([head_on(d=d)], odo(), np.array([1.0, 0.0]))
    want = FAIL_SAFE_NONFINITE_ESTIMATE if math.isinf(d) else FAIL_SAFE_RANGE_BELOW_MIN
    assert res.status == want and res.active
    assert np.array_equal(res.u_safe, braking(filt, 10.0))


def test_range_at_the_minimum_is_an_ordinary_row(filt):
    res = filt.certify([head_on(d=MIN_RANGE_M)], odo(), np.array([1.0, 0.0]))
    assert not res.status.startswith("fail_safe:")
    assert res.track_ids == (1,) and np.all(np.isfinite(res.cbf_row))


def test_range_propagated_below_the_minimum_is_the_maximum_threat(filt):
    """1 m ahead 0.1 s ago, closing at 10 m/s: at the odometry's time it is on the ownship."""
    old = IntruderEstimate(1, 0.0, 1.0, 0.0, -10.0, 0.0, np.array([0.0, 0.0]), 0.0)
    res = filt.certify([old], odo(t=0.1), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_RANGE_BELOW_MIN
    assert np.array_equal(res.u_safe, braking(filt, 10.0))


def test_nonfinite_outranks_range_below_min(filt):
    res = filt.certify([head_on(d=0.0), head_on(theta=NAN)], odo(), np.array([1.0, 0.0]))
    assert res.status == FAIL_SAFE_NONFINITE_ESTIMATE


# ------------------------------------------------------------------ a row of zero norm


def hovering():
    """Ownship at rest heading north; intruder due east, 60 m, flying west at 10 m/s: the row
    k [cos(alpha - chi), v sin(alpha - chi)] is zero (v = 0, line of sight perpendicular)."""
    o = odo(v=0.0)
    est = IntruderEstimate(1, 0.0, 60.0, math.pi / 2, -10.0, 0.0, np.array([0.0, -10.0]),
                           -math.pi / 2)
    return est, o


class _RefusingSolver:
    """Test double of OSQP's compiled solver: any use fails the test."""

    def __getattr__(self, name):
        raise AssertionError(f"OSQP was called for a zero row ({name})")


def _no_osqp(f):
    # the solver behind each QP is replaced (the QP objects themselves may be compiled classes,
    # whose methods cannot be patched)
    f._hard._ext = _RefusingSolver()
    f._rel._ext = _RefusingSolver()


def test_zero_row_with_positive_bound_is_decided_without_osqp(filt):
    """0 . u >= bound > 0 holds nowhere and its violation does not depend on u: the least
    violating inputs are the whole box, and of those the nearest to u_nom is clip(u_nom)."""
    est, o = hovering()
    _no_osqp(filt)
    u_nom = np.array([3.0, -2.0])
    res = filt.certify([est], o, u_nom)
    assert np.array_equal(res.cbf_row, [[0.0, 0.0]])
    bound = float(res.cbf_bound[0])
    assert bound > 0.0
    assert res.status == "relaxed" and res.active and not res.feasible
    lo, hi = filt.limits.box(0.0)
    np.testing.assert_array_equal(res.u_safe, np.clip(u_nom, lo, hi))
    assert res.slack[0] == bound and res.margin[0] == -bound
    assert res.solve_time_s < 1e-3


def test_zero_row_with_nonpositive_bound_holds_everywhere(filt):
    """The same geometry with the intruder flying away (bound < 0): inactive, u = u_nom."""
    est, o = hovering()
    est = dataclasses.replace(est, v_int_ne=np.array([0.0, 10.0]), d_dot_mps=10.0)
    _no_osqp(filt)
    res = filt.certify([est], o, np.array([1.5, 0.1]))
    assert res.cbf_bound[0] <= 0.0
    assert res.status == "inactive" and np.array_equal(res.u_safe, [1.5, 0.1])


def test_zero_row_beside_an_active_row(filt):
    """A zero row with bound <= 0 imposes nothing; with bound > 0 it is violated by the same
    amount everywhere, so the answer is the other row's exact solution, reported relaxed."""
    lo, hi = -np.ones(2), np.ones(2)
    rows = np.array([[0.0, 0.0], [1.0, 0.0]])
    u_nom = np.array([0.0, 0.5])
    res = filt.solve_qp(rows, np.array([-0.5, 0.2]), u_nom, lo, hi)
    assert res.status == "solved" and res.feasible
    np.testing.assert_allclose(res.u_safe, [0.2, 0.5], atol=1e-7)
    res = filt.solve_qp(rows, np.array([0.5, 0.2]), u_nom, lo, hi)
    assert res.status == "relaxed" and not res.feasible
    np.testing.assert_allclose(res.u_safe, [0.2, 0.5], atol=1e-7)
    np.testing.assert_allclose(res.slack, [0.5, 0.0], atol=1e-7)


def test_row_below_the_zero_threshold_is_zeroed(filt):
    res = filt.solve_qp(np.array([[1e-13, -3e-12]]), np.array([0.3]), np.zeros(2),
                        -np.ones(2), np.ones(2))
    assert np.array_equal(res.cbf_row, [[0.0, 0.0]])
    assert res.status == "relaxed" and np.array_equal(res.u_safe, [0.0, 0.0])


def test_solve_qp_refuses_nonfinite_input(filt):
    from visafe.control import ControlError

    good = (np.array([[1.0, 0.0]]), np.array([0.1]), np.zeros(2), -np.ones(2), np.ones(2))
    for k in range(5):
        args = list(good)
        args[k] = np.array(args[k], dtype=float)
        args[k].flat[0] = NAN
        with pytest.raises(ControlError, match="must be finite"):
            filt.solve_qp(*args)


# ------------------------------------------------------------------ no intruder


def test_no_intruder_clips_u_nom_to_the_box(filt):
    res = filt.certify([], odo(), np.array([2.0, -1.0]))
    lo, hi = filt.limits.box(10.0)
    assert res.status == "no_intruder" and not res.active
    np.testing.assert_array_equal(res.u_safe, np.clip([2.0, -1.0], lo, hi))
    np.testing.assert_array_equal(res.u_nom, [2.0, -1.0])


# ------------------------------------------------------------------ the answer, not the route


# Encounters where OSQP stopped at its iteration cap (a fresh filter, osqp 1.x) or where the
# shared filter's warm start changed OSQP's route; (d, theta, v_own, v_int, chi_int, u_nom)
ROUTE_CASES = [
    (266.4192889101125, -1.6997711666565392, 2.996693740220441, 23.123947870986218,
     1.4311650733577084, (1.0816329957483815, -0.26287898152454714)),
    (114.9721978120946, 1.262200117443613, 9.891001190473967, 19.73665342038856,
     -1.9642487949662215, (3.533855363685767, 0.29439848907584376)),
    (174.81768856541646, -1.8661431928294485, 5.763451836356035, 23.68114359212717,
     0.8081469156209513, (-0.6888642756609498, -0.9698472817161078)),
    (438.2798846801445, 1.1386056932735746, 9.105020899544263, 27.61347795341148,
     -1.8517440271870798, (-1.9219337073845448, -0.1444180831151045)),
]


def _encounter(d, th, v, vi, ci):
    p = d * np.array([math.cos(th), math.sin(th)])
    vint = vi * np.array([math.cos(ci), math.sin(ci)])
    vr = vint - np.array([v, 0.0])
    return IntruderEstimate(1, 0.0, d, th, float(p @ vr) / d,
                            float(p[0] * vr[1] - p[1] * vr[0]) / d**2, vint, ci), odo(v=v)


def _one_row_exact(r, b, u0, lo, hi):
    """argmin |u - u0| over {r . u >= b} in the box, by the problem's candidates."""
    uc = np.clip(u0, lo, hi)
    if r @ uc >= b:
        return uc
    cands = [np.array(c) for c in ((lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]),
                                   (hi[0], hi[1]))]
    cands.append(u0 + (b - r @ u0) / (r @ r) * r)
    for j in range(2):
        for x in (lo[j], hi[j]):
            k = 1 - j
            if abs(r[k]) > 1e-15:
                c = np.empty(2)
                c[j], c[k] = x, (b - r[j] * x) / r[k]
                cands.append(c)
    ok = [c for c in cands if np.all(c >= lo - 1e-12) and np.all(c <= hi + 1e-12)
          and r @ c >= b - 1e-12]
    return min(ok, key=lambda c: float(np.sum((c - u0) ** 2)))


@pytest.mark.parametrize("case", range(len(ROUTE_CASES)))
def test_hard_route_cases_give_the_exact_answer_fresh_or_warm(case):
    d, th, v, vi, ci, u0 = ROUTE_CASES[case]
    est, o = _encounter(d, th, v, vi, ci)
    fresh = SafetyFilter(CBFParams(d_thr_m=30.0), ActuationLimits())
    lo, hi = fresh.limits.box(v)
    u_nom = np.clip(np.array(u0), lo, hi)
    a = fresh.certify([est], o, u_nom)
    assert a.feasible and (a.status == "solved" or a.status.startswith("solved_fallback:"))
    exact = _one_row_exact(a.cbf_row[0], a.cbf_bound[0], u_nom, lo, hi)
    np.testing.assert_allclose(a.u_safe, exact, atol=1e-7)
    # the same problem again (warm), and after every other case (another history)
    np.testing.assert_allclose(fresh.certify([est], o, u_nom).u_safe, exact, atol=1e-7)
    for other in ROUTE_CASES:
        e2, o2 = _encounter(*other[:5])
        fresh.certify([e2], o2, np.clip(np.array(other[5]), *fresh.limits.box(other[2])))
    np.testing.assert_allclose(fresh.certify([est], o, u_nom).u_safe, exact, atol=1e-7)


enc_st = st.tuples(
    st.floats(40.0, 600.0),
    st.floats(-math.pi, math.pi),
    st.floats(2.0, 10.0),
    st.floats(0.0, 30.0),
    st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-4.0, 4.0), st.floats(-1.5, 1.5)),
)


@settings(max_examples=40, deadline=None)
@given(st.lists(enc_st, min_size=1, max_size=6), enc_st)
def test_answer_does_not_depend_on_the_warm_start_history(history, case):
    """Any sequence of earlier problems on the same filter leaves the same u_safe."""
    d, th, v, vi, ci, u0 = case
    est, o = _encounter(d, th, v, vi, ci)
    warm = SafetyFilter(CBFParams(d_thr_m=30.0), ActuationLimits())
    for h in history:
        e2, o2 = _encounter(*h[:5])
        warm.certify([e2], o2, np.clip(np.array(h[5]), *warm.limits.box(h[2])))
    lo, hi = warm.limits.box(v)
    u_nom = np.clip(np.array(u0), lo, hi)
    a = warm.certify([est], o, u_nom)
    b = SafetyFilter(CBFParams(d_thr_m=30.0), ActuationLimits()).certify([est], o, u_nom)
    assert a.feasible == b.feasible
    np.testing.assert_allclose(a.u_safe, b.u_safe, atol=1e-6)
    if a.feasible:
        exact = _one_row_exact(a.cbf_row[0], a.cbf_bound[0], u_nom, lo, hi)
        np.testing.assert_allclose(a.u_safe, exact, atol=1e-6)


class _StoppedShortSolver:
    """Test double around OSQP's compiled solver: it solves, then reports that it stopped short.

    The cold retry's warm start is skipped (the solver's state stays the real one's).
    """

    class _Info:
        status_val = -2
        status = "maximum iterations reached"

    def __init__(self, solver):
        self._solver = solver
        self.info = self._Info()

    def warm_start(self, *_args):
        pass

    def __getattr__(self, name):
        return getattr(self._solver, name)


def _forced_fallback(f: SafetyFilter) -> SafetyFilter:
    """Make both OSQP problems of f report that they stopped short: every solve falls back."""
    for qp in (f._hard, f._rel):
        qp._ext = _StoppedShortSolver(qp._ext)
    return f


def _relaxed_cost(f: SafetyFilter, rows, bounds, u, u_nom):
    """The relaxed QP's objective with the slacks eliminated (normalised rows)."""
    nrm = np.linalg.norm(rows, axis=1)
    viol = np.maximum(bounds / nrm - (rows / nrm[:, None]) @ u, 0.0)
    return 0.5 * float(np.sum((u - u_nom) ** 2)) + f.slack_weight * float(np.sum(viol))


def test_one_infeasible_row_is_relaxed_in_closed_form():
    """Head-on, infeasible, the row nearly along v_dot. The row is violated everywhere in the
    box, so the relaxed objective is 1/2 |u - u_nom|^2 - w r . u + const there: u_safe is
    clip(u_nom + w r) exactly (chi_dot = w r_chi = 0.2, not the box's edge), without OSQP
    (whose tolerance is relative to w: about 3e-5 off here)."""
    lo, hi = np.array([-2.5, -0.283]), np.array([0.15, 0.283])
    rows, bounds, u_nom = np.array([[-1.0, 2e-7]]), np.array([3.0]), np.array([0.1, 0.0])
    exact = np.array([-2.5, 1e6 * 2e-7 / math.hypot(1.0, 2e-7)])
    f = SafetyFilter()
    _no_osqp(f)
    res = f.solve_qp(rows, bounds, u_nom, lo, hi)
    assert res.status == "relaxed" and not res.feasible
    np.testing.assert_allclose(res.u_safe, exact, atol=1e-12)


def test_relaxed_fallback_gives_the_relaxed_qps_exact_answer():
    """One row infeasible, one satisfiable (chi_dot >= 0.25): the exact relaxed answer is
    [-2.5, 0.25]; OSQP gets it within its tolerance, the enumeration exactly."""
    lo, hi = np.array([-2.5, -0.283]), np.array([0.15, 0.283])
    rows, bounds = np.array([[-1.0, 2e-7], [0.0, 1.0]]), np.array([3.0, 0.25])
    u_nom = np.array([0.1, 0.0])
    osqp_route = SafetyFilter().solve_qp(rows, bounds, u_nom, lo, hi)
    assert osqp_route.status == "relaxed"
    np.testing.assert_allclose(osqp_route.u_safe, [-2.5, 0.25], atol=1e-4)
    fallback = _forced_fallback(SafetyFilter()).solve_qp(rows, bounds, u_nom, lo, hi)
    assert fallback.status == "relaxed_fallback:maximum_iterations_reached"
    np.testing.assert_allclose(fallback.u_safe, [-2.5, 0.25], atol=1e-12)


rows4_st = st.lists(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0)).filter(
        lambda r: math.hypot(r[0], r[1]) > 0.05
    ),
    min_size=1,
    max_size=4,
)
box_st = st.tuples(
    st.floats(-3.0, -0.01), st.floats(0.01, 3.0), st.floats(-1.0, -0.01), st.floats(0.01, 1.0)
)


@settings(max_examples=150, deadline=None)
@given(rows4_st, st.tuples(st.floats(-4.0, 4.0), st.floats(-1.5, 1.5)), box_st,
       st.sampled_from([1e2, 1e4, 1e6]))
def test_fallback_route_gives_the_osqp_routes_answer(rows, u0, box, w):
    """Hard or relaxed, one row or four: the 2-D enumeration gives OSQP's answer. Hard: to
    1e-6. Relaxed: OSQP's tolerance is relative to the weight w, so the check is the exact
    relation of a 1-strongly convex objective F: the enumeration's F is no worse, and
    |u_osqp - u*|^2 <= 2 (F(u_osqp) - F(u*))."""
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    r = np.array([x[:2] for x in rows])
    b = np.array([x[2] for x in rows])
    u_nom = np.array(u0)
    a = SafetyFilter(slack_weight=w).solve_qp(r, b, u_nom, lo, hi)
    c = _forced_fallback(SafetyFilter(slack_weight=w)).solve_qp(r, b, u_nom, lo, hi)
    assert a.feasible == c.feasible
    if "fallback" in a.status or "inaccurate" in a.status:
        return  # OSQP stopped short itself: it has no answer of its own to compare with
    if a.feasible:
        np.testing.assert_allclose(c.u_safe, a.u_safe, atol=2e-6)
    else:
        f = SafetyFilter(slack_weight=w)
        cost_a = _relaxed_cost(f, r, b, a.u_safe, u_nom)
        cost_c = _relaxed_cost(f, r, b, c.u_safe, u_nom)
        rounding = 1e-12 * max(1.0, abs(cost_a))
        assert cost_c <= cost_a + rounding
        gap = max(cost_a - cost_c, 0.0) + rounding
        assert np.linalg.norm(c.u_safe - a.u_safe) <= math.sqrt(2.0 * gap) + 1e-7
