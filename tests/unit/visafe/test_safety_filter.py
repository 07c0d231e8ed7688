"""SafetyFilter (the CBF-QP on OSQP): exactness, activity/slack semantics, forward invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from visafe.control import (
    ActuationLimits,
    CBFParams,
    ControlError,
    NominalController,
    SafetyFilter,
    barrier,
    feasible_in_box,
)
from visafe.types import IntruderEstimate, Odometry

# ------------------------------------------------------------------ closed forms (test-only)


def _max_over_box(r, lo, hi):
    return sum(max(r[j] * lo[j], r[j] * hi[j]) for j in range(2))


def closed_form_one_row(r, b, u0, lo, hi):
    """argmin |u - u0|^2 s.t. r . u >= b, lo <= u <= hi (feasible): the projection of u0 onto
    the box if that satisfies the row, else onto the segment {r . u = b} inside the box."""
    r, u0, lo, hi = (np.asarray(x, float) for x in (r, u0, lo, hi))
    uc = np.clip(u0, lo, hi)
    if r @ uc >= b:
        return uc
    p0 = b * r / (r @ r)
    dv = np.array([-r[1], r[0]])
    t_lo, t_hi = -math.inf, math.inf
    for j in range(2):
        if abs(dv[j]) < 1e-15:
            assert lo[j] - 1e-9 <= p0[j] <= hi[j] + 1e-9
            continue
        t1, t2 = (lo[j] - p0[j]) / dv[j], (hi[j] - p0[j]) / dv[j]
        t_lo, t_hi = max(t_lo, min(t1, t2)), min(t_hi, max(t1, t2))
    assert t_lo <= t_hi + 1e-12
    t = min(max(dv @ (u0 - p0) / (dv @ dv), t_lo), t_hi)
    return p0 + t * dv


def exact_multi_row(rows, bounds, u0, lo, hi, tol=1e-9):
    """The QP's exact solution by enumeration: the optimum is u0, the projection of u0 onto
    one constraint line, or a vertex where two lines meet; keep the best feasible one."""
    rows, bounds, u0, lo, hi = (np.asarray(x, float) for x in (rows, bounds, u0, lo, hi))
    normals = np.vstack([rows, np.eye(2), -np.eye(2)])
    offsets = np.concatenate([bounds, lo, -hi])
    cands = [u0]
    for nv, c in zip(normals, offsets, strict=True):
        cands.append(u0 + (c - nv @ u0) / (nv @ nv) * nv)
    for i in range(len(offsets)):
        for j in range(i + 1, len(offsets)):
            m = np.array([normals[i], normals[j]])
            if abs(np.linalg.det(m)) > 1e-12:
                cands.append(np.linalg.solve(m, [offsets[i], offsets[j]]))
    best = None
    for c in cands:
        if np.all(normals @ c - offsets >= -tol):
            if best is None or np.sum((c - u0) ** 2) < np.sum((best - u0) ** 2):
                best = c
    return best


# ------------------------------------------------------------------ helpers


def odo(v=10.0, chi=0.0, t=0.0, p_ne=(0.0, 0.0)):
    return Odometry(
        time_s=t,
        p_ned=np.array([p_ne[0], p_ne[1], -30.0]),
        v_ned=np.array([v * math.cos(chi), v * math.sin(chi), 0.0]),
        euler_rad=np.array([0.0, -0.5, chi]),
        omega_body=np.zeros(3),
    )


def truth_estimate(p_own, v_own_ne, p_int, v_int_ne, t=0.0, track_id=1, confirmed=True):
    rel = np.asarray(p_int, float) - np.asarray(p_own, float)
    vr = np.asarray(v_int_ne, float) - np.asarray(v_own_ne, float)
    d = float(np.hypot(*rel))
    return IntruderEstimate(
        track_id=track_id,
        time_s=t,
        d_m=d,
        theta_rad=math.atan2(rel[1], rel[0]),
        d_dot_mps=float(rel @ vr) / d,
        theta_dot_rad_s=float(rel[0] * vr[1] - rel[1] * vr[0]) / d**2,
        v_int_ne=np.asarray(v_int_ne, float).copy(),
        chi_int_rad=math.atan2(v_int_ne[1], v_int_ne[0]),
        confirmed=confirmed,
    )


@pytest.fixture(scope="module")
def filt():
    return SafetyFilter(CBFParams(d_thr_m=30.0), ActuationLimits(), max_intruders=4)


# ------------------------------------------------------------------ the QP is exact

rows_st = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).filter(
    lambda r: math.hypot(*r) > 0.05
)
box_st = st.tuples(
    st.floats(-3.0, -0.01), st.floats(0.01, 3.0), st.floats(-1.0, -0.01), st.floats(0.01, 1.0)
)
u_st = st.tuples(st.floats(-4.0, 4.0), st.floats(-1.5, 1.5))


@settings(max_examples=150, deadline=None)
@given(rows_st, st.floats(-3.0, 3.0), u_st, box_st)
def test_osqp_equals_closed_form_one_row(filt, r, b, u0, box):
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    assume(_max_over_box(r, lo, hi) >= b + 1e-6)  # feasible (not razor-thin)
    res = filt.solve_qp(np.array([r]), np.array([b]), np.array(u0), lo, hi)
    expected = closed_form_one_row(r, b, u0, lo, hi)
    np.testing.assert_allclose(res.u_safe, expected, atol=1e-6)
    assert res.feasible and np.all(res.slack == 0.0)
    assert res.margin[0] >= -1e-7
    assert res.active == (not (np.array(r) @ np.clip(u0, lo, hi) >= b))


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(rows_st, st.floats(0.0, 2.0)), min_size=2, max_size=4),
    u_st,
    box_st,
    st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
)
def test_osqp_equals_exact_solution_several_rows(filt, rs, u0, box, frac):
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    u_f = lo + np.array(frac) * (hi - lo)  # a point of the box every row admits
    rows = np.array([x[0] for x in rs])
    bounds = rows @ u_f - np.array([x[1] for x in rs])
    expected = exact_multi_row(rows, bounds, u0, lo, hi)
    res = filt.solve_qp(rows, bounds, np.array(u0), lo, hi)
    assert res.feasible and np.all(res.slack == 0.0), res.status
    assert res.status in ("inactive", "solved") or res.status.startswith("solved_fallback:")
    np.testing.assert_allclose(res.u_safe, expected, atol=1e-6)
    assert np.all(res.margin >= -1e-7)


def test_thin_wedge_falls_back_to_the_exact_2d_solution():
    """Two nearly opposite rows leave a 7-degree wedge; OSQP (cold) needs ~6750 iterations
    for eps 1e-8, beyond the filter's cap of 2000: the enumeration fallback answers exactly."""
    f = SafetyFilter(max_intruders=2)
    rows, bounds = np.array([[0.0, -1.0], [0.125, 1.0]]), np.zeros(2)
    res = f.solve_qp(rows, bounds, np.array([-1.0, 0.0]), -np.ones(2), np.ones(2))
    assert res.feasible and res.status.startswith("solved"), res.status
    np.testing.assert_allclose(res.u_safe, [0.0, 0.0], atol=1e-9)
    assert np.all(res.slack == 0.0)


@settings(max_examples=100, deadline=None)
@given(rows_st, st.floats(1e-5, 3.0), u_st, box_st)
def test_infeasible_row_is_relaxed_with_slack(filt, r, excess, u0, box):
    lo, hi = np.array([box[0], box[2]]), np.array([box[1], box[3]])
    best = _max_over_box(r, lo, hi)
    b = best + excess  # no u in the box satisfies the row
    res = filt.solve_qp(np.array([r]), np.array([b]), np.array(u0), lo, hi)
    assert res.status == "relaxed" or res.status.startswith("relaxed_fallback:")
    assert not res.feasible and res.active
    assert res.slack[0] > 0.0
    assert res.slack[0] == pytest.approx(b - np.array(r) @ res.u_safe, abs=1e-9)
    # heavily weighted (linear, exact-penalty) slack: the relaxed answer is the least
    # violating input in the box, up to the weight's trade-off: a component j whose row
    # entry is below width_j / w stays short of its extreme by < width_j (KKT)
    width2 = float(np.sum((hi - lo) ** 2))
    tol = 1e-6 + width2 / filt.slack_weight * math.hypot(*r)
    assert np.array(r) @ res.u_safe == pytest.approx(best, abs=tol)
    assert np.all(res.u_safe >= lo) and np.all(res.u_safe <= hi)


def test_feasible_in_box_decides_polygons():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    s = 1 / math.sqrt(2)
    # two half-planes u1 + u2 >= 1.2 s... and u1 - u2 >= 0: feasible near (1, 0.3)
    assert feasible_in_box(np.array([[s, s], [s, -s]]), np.array([0.5, 0.0]), lo, hi)
    # u1 >= 0.5 and -u1 >= -0.2 (u1 <= 0.2): empty
    assert not feasible_in_box(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, -0.2]), lo, hi)
    # each row feasible alone in the box, jointly infeasible inside it
    assert not feasible_in_box(np.array([[s, s], [-s, 0.0 - s]]), np.array([1.0, 0.5]), lo, hi)


# ------------------------------------------------------------------ certify semantics


def test_no_intruder_passes_u_nom_without_solving(filt):
    u_nom = np.array([0.1, -0.05])
    res = filt.certify([], odo(), u_nom)
    assert np.array_equal(res.u_safe, u_nom) and res.status == "no_intruder"
    assert res.solve_time_s == 0.0 and not res.active and res.feasible
    assert math.isnan(res.h_max) and res.h.shape == (0,)
    unconfirmed = truth_estimate([0, 0], [10, 0], [100, 0], [-10, 0], confirmed=False)
    res = filt.certify([unconfirmed], odo(), u_nom)
    assert np.array_equal(res.u_safe, u_nom) and res.status == "no_intruder"


def test_inactive_returns_u_nom_exactly(filt):
    u_nom = np.array([0.05, 0.1])
    far = truth_estimate([0, 0], [10, 0], [3000.0, 500.0], [-10.0, 0.0])
    res = filt.certify([far], odo(), u_nom)
    assert res.status == "inactive" and not res.active
    assert np.array_equal(res.u_safe, u_nom)
    assert res.h[0] < 0.0 and res.margin[0] >= 0.0 and res.slack[0] == 0.0
    assert res.solve_time_s == 0.0


@settings(max_examples=150, deadline=None)
@given(
    st.floats(40.0, 1500.0),
    st.floats(-math.pi, math.pi),
    st.floats(2.0, 10.0),
    st.floats(0.0, 30.0),
    st.floats(-math.pi, math.pi),
    u_st,
)
def test_certify_matches_closed_form_on_random_encounters(filt, d, th, v, vi, ci, u0):
    v_int = vi * np.array([math.cos(ci), math.sin(ci)])
    est = truth_estimate([0.0, 0.0], [v, 0.0], d * np.array([math.cos(th), math.sin(th)]), v_int)
    lo, hi = filt.limits.box(v)
    u_nom = np.clip(np.array(u0), lo, hi)
    res = filt.certify([est], odo(v=v), u_nom)
    r, b = res.cbf_row[0], res.cbf_bound[0]
    feasible = _max_over_box(r / np.linalg.norm(r), lo, hi) >= b / np.linalg.norm(r)
    assume(abs(_max_over_box(r, lo, hi) - b) > 1e-7)  # not on the razor's edge
    # judge the answer, not the route: the shared filter's warm-start history decides whether
    # OSQP converges or the exact 2-D fallback answers ("..._fallback:<osqp status>")
    if r @ u_nom >= b:
        assert res.status == "inactive" and np.array_equal(res.u_safe, u_nom)
    elif feasible:
        assert res.status == "solved" or res.status.startswith("solved_fallback:"), res.status
        assert res.feasible and res.slack[0] == 0.0
        np.testing.assert_allclose(res.u_safe, closed_form_one_row(r, b, u_nom, lo, hi), atol=1e-6)
        assert r @ res.u_safe - b >= -1e-7  # the CBF condition holds at the solution
    else:
        assert res.status == "relaxed" or res.status.startswith("relaxed_fallback:"), res.status
        assert not res.feasible and res.slack[0] > 0.0
        # the least-violating input in the box, up to the linear weight's trade-off (KKT)
        tol = 1e-6 + float(np.sum((hi - lo) ** 2)) / filt.slack_weight * np.linalg.norm(r)
        assert r @ res.u_safe == pytest.approx(_max_over_box(r, lo, hi), abs=tol)
    assert res.h[0] == pytest.approx(barrier(est.d_m, est.d_dot_mps, filt.params), abs=1e-9)


def test_rows_load_and_unload_across_calls(filt):
    o = odo()
    a = truth_estimate([0, 0], [10, 0], [300.0, 20.0], [-10.0, 0.0], track_id=1)
    b = truth_estimate([0, 0], [10, 0], [250.0, -60.0], [-5.0, 5.0], track_id=2)
    c = truth_estimate([0, 0], [10, 0], [200.0, 150.0], [0.0, -15.0], track_id=3)
    u_nom = np.array([0.0, 0.0])
    lo, hi = filt.limits.box(10.0)
    for ests in ([a], [a, b, c], [b], [c, a], [a]):
        res = filt.certify(ests, o, u_nom)
        assert res.track_ids == tuple(e.track_id for e in ests)
        if res.feasible:
            expected = exact_multi_row(res.cbf_row, res.cbf_bound, u_nom, lo, hi, tol=1e-7)
            np.testing.assert_allclose(res.u_safe, expected, atol=1e-6)
        else:
            assert np.any(res.slack > 0.0)


def test_keeps_the_most_threatening_intruders():
    f = SafetyFilter(CBFParams(d_thr_m=30.0), max_intruders=2)
    ests = [
        truth_estimate([0, 0], [10, 0], [2000.0, 0.0], [-10.0, 0.0], track_id=1),
        truth_estimate([0, 0], [10, 0], [300.0, 10.0], [-10.0, 0.0], track_id=2),
        truth_estimate([0, 0], [10, 0], [500.0, 0.0], [-20.0, 0.0], track_id=3),
    ]
    res = f.certify(ests, odo(), np.zeros(2))
    assert set(res.track_ids) == {2, 3}
    assert res.h_max == pytest.approx(max(res.h))


def test_old_estimate_is_propagated_to_the_odometry_time(filt):
    v_own, v_int = np.array([10.0, 0.0]), np.array([-10.0, 2.0])
    p_int0 = np.array([400.0, 30.0])
    old = truth_estimate([0, 0], v_own, p_int0, v_int, t=0.0)
    # at t = 0.2 s the ownship is at v_own * 0.2 and the intruder at p_int0 + v_int * 0.2
    new = truth_estimate(v_own * 0.2, v_own, p_int0 + v_int * 0.2, v_int, t=0.2)
    o = odo(t=0.2, p_ne=v_own * 0.2)
    r_old = filt.certify([old], o, np.zeros(2))
    r_new = filt.certify([new], o, np.zeros(2))
    np.testing.assert_allclose(r_old.h, r_new.h, atol=1e-9)
    np.testing.assert_allclose(r_old.cbf_bound, r_new.cbf_bound, atol=1e-9)


def test_certified_command_is_a_complete_frozen_dataclass(filt):
    import dataclasses

    est = truth_estimate([0, 0], [10, 0], [400.0, 20.0], [-10.0, 0.0])
    for ests in ([], [est]):
        res = filt.certify(ests, odo(), np.zeros(2))
        names = [f.name for f in dataclasses.fields(res)]
        # the fast constructor sets every field (compiled, a native class: its slots)
        present = (vars(res) if hasattr(res, "__dict__")
                   else {n: getattr(res, n) for n in type(res).__mypyc_attrs__})
        assert sorted(present) == sorted(names)
        if not math.isnan(res.h_max):  # nan equals itself only as the same object (pure Python)
            assert res == dataclasses.replace(res)  # eq over all fields works
        with pytest.raises(dataclasses.FrozenInstanceError):
            res.status = "x"


def test_bad_input():
    with pytest.raises(ControlError, match="max_intruders"):
        SafetyFilter(max_intruders=0)
    with pytest.raises(ControlError, match="slack_weight"):
        SafetyFilter(slack_weight=0.0)
    f = SafetyFilter()
    with pytest.raises(ControlError, match="u_nom"):
        f.certify([], odo(), np.array([np.nan, 0.0]))
    with pytest.raises(ControlError, match="rows"):
        f.solve_qp(np.zeros((5, 2)), np.zeros(5), np.zeros(2), -np.ones(2), np.ones(2))


# ------------------------------------------------------------------ forward invariance


def simulate(v_int, chi_int, offset_m, params, dt=0.01, v_own=10.0, limits=None, margin=0.05):
    """Unicycle ownship (north at v_own, PD on the route) filtered by the CBF against a
    constant-velocity intruder, truth perception at every step. The intruder is placed on
    the track that would pass offset_m from the ownship, at the smallest range that starts
    inside {h <= -margin}. Returns (d_min, h_max, all_feasible, n_active)."""
    limits = limits or ActuationLimits()
    vi = v_int * np.array([math.cos(chi_int), math.sin(chi_int)])
    vo = np.array([v_own, 0.0])
    vrel = vi - vo
    closing = float(np.hypot(*vrel))
    e = vrel / closing
    d0 = (params.c + params.d_thr_m**params.n + params.k * closing + margin) ** (1 / params.n)
    p_int = -e * d0 + np.array([-e[1], e[0]]) * offset_m
    p_own, v, chi = np.zeros(2), v_own, 0.0
    filt = SafetyFilter(params, limits)
    nom = NominalController(0.0, v_own, limits)
    est0 = truth_estimate(p_own, vo, p_int, vi)
    assert barrier(est0.d_m, est0.d_dot_mps, params) <= 0.0  # starts inside the safe set
    assert est0.d_m >= params.d_thr_m
    d_min, h_max, feasible, n_active, t = math.inf, -math.inf, True, 0, 0.0
    t_end = d0 / closing + 60.0
    while t < t_end:
        vo = v * np.array([math.cos(chi), math.sin(chi)])
        est = truth_estimate(p_own, vo, p_int, vi, t=t)
        o = Odometry(
            t,
            np.array([*p_own, -30.0]),
            np.array([*vo, 0.0]),
            np.array([0.0, 0.0, chi]),
            np.zeros(3),
        )
        res = filt.certify([est], o, nom.command(o))
        d_min = min(d_min, est.d_m)
        h_max = max(h_max, res.h_max)
        feasible &= res.feasible
        n_active += res.active
        u = res.u_safe
        chi_m, v_m = chi + 0.5 * u[1] * dt, v + 0.5 * u[0] * dt
        p_own = p_own + v_m * dt * np.array([math.cos(chi_m), math.sin(chi_m)])
        v, chi = v + u[0] * dt, chi + u[1] * dt
        p_int = p_int + vi * dt
        t += dt
        if est.d_dot_mps > 0.0 and est.d_m > 3 * params.d_thr_m and not res.active and t > 5:
            break  # the encounter is over
    return d_min, h_max, feasible, n_active


# (intruder speed m/s, intruder course rad, CPA offset m): ownship 10 m/s north
GRID = {
    "head-on 10 m/s": (10.0, math.pi, 0.0),
    "head-on 20 m/s, 5 m offset": (20.0, math.pi, 5.0),
    "head-on 30 m/s, 5 m offset": (30.0, math.pi, -5.0),
    "crossing 5 m/s from the right": (5.0, -math.pi / 2, 0.0),
    "crossing 20 m/s from the left": (20.0, math.pi / 2, 0.0),
    "overtake 5 m/s": (5.0, 0.0, 2.0),
}


@pytest.mark.parametrize("case", list(GRID))
def test_forward_invariance_grid(case):
    params = CBFParams(d_thr_m=30.0)
    d_min, h_max, feasible, n_active = simulate(*GRID[case], params)
    assert n_active > 0  # the filter had to act: the nominal plan alone would collide
    assert feasible, f"{case}: QP became infeasible (d_min {d_min:.1f} m)"
    assert d_min >= params.d_thr_m, f"{case}: d_min {d_min:.2f} m"
    assert h_max <= 1e-3, f"{case}: h left the safe set, h_max {h_max:.4f}"


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(
    st.floats(5.0, 30.0),
    st.floats(-math.pi, math.pi),
    st.floats(-20.0, 20.0),
    st.floats(10.0, 60.0),
)
def test_forward_invariance_random(v_int, chi_int, offset, d_thr):
    params = CBFParams(d_thr_m=d_thr)
    rel_speed = math.hypot(v_int * math.cos(chi_int) - 10.0, v_int * math.sin(chi_int))
    assume(rel_speed > 2.0)
    d_min, h_max, feasible, _ = simulate(v_int, chi_int, offset, params)
    if feasible:
        assert d_min >= d_thr
        assert h_max <= 1e-3
