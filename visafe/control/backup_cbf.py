"""The input-aware barrier: a backup-manoeuvre CBF (see visafe/control/BARRIERS.md).

Same plane, frames and models as :mod:`visafe.control.cbf`: NED North/East, p = p_int - p_own
(the intruder relative to the ownship), unicycle ownship with state (v, chi) and input
u = [v_dot, chi_dot], constant-velocity intruder v_int (2,).

The backup manoeuvres. For an escape course chi_e the backup controller holds the speed and
turns at the box's full course rate Omega(v) = ActuationLimits.chi_dot_limit(v) the short way
to chi_e, then flies straight along it:

    u_b = [0, sign(wrap(chi_e - chi)) Omega(v)]  until chi = chi_e,  then u_b = [0, 0].

The escape courses are fixed relative to the intruder's course (chi_int + k 30 deg, k = 0..11)
plus "hold the present course"; every one of them stays the same along its own flow (the
intruder's course is constant), which is what makes the flow property below hold.

Barrier. d_b(tau; x) is the horizontal range tau seconds ahead if the ownship flew backup b
from state x = (p, v, chi) (closed form: an arc, then a straight line; the straight part's
closest approach is closed form too). With

    H_b(x) = min_{tau >= 0} d_b(tau; x) - d_thr,     H(x) = max_b H_b(x),
    h = -H  (m; h <= 0 is safe, the paper's sign convention),

h <= 0 says that some backup manoeuvre inside the box keeps the separation for ever.
Flow property: along backup b's own flow, H_b(phi_b(t, x)) = min_{tau >= t} d_b(tau; x) is
non-decreasing, so u_b satisfies dH_b/dt >= 0 >= -lam H_b wherever H_b >= 0. The CBF row
is that of the best backup b* (the active piece of the max, a valid non-smooth barrier):

    dH/dt = L_f H + L_g H u >= -lam H   <=>   row . u >= bound,
    row = L_g H = [dd/dv, dd/dchi] at (tau*, b*),   bound = lam h - L_f H,
    L_f H = e* . (v_int - v [cos chi, sin chi]),    e* = p(tau*) / |p(tau*)|

(Danskin / the envelope theorem: the derivative of the minimum is that of d at the
minimiser tau*). So wherever h <= 0 and v_min <= v <= v_max, u_b is in the box and satisfies
the row: the QP is feasible (the proof and its conditions are in BARRIERS.md).

dd/dv and dd/dchi at fixed tau* come from the closed-form trajectory's derivatives
(:func:`displacement_gradient`; it is smooth in (v, chi) at fixed tau: the arc's end and the
straight part join with equal velocity). Everything is plain floats and Python complex
numbers (the arrays would be tiny: numpy's per-call overhead cost more than the arithmetic);
the arcs share two sampled circles and are sampled only where a bound says they could matter
(:func:`closest_backup`).

Options for estimated (not exact) states, BARRIERS.md section 5: the filter passes d_thr plus
its margin (``CBFParams.margin_m``) as ``d_thr_m``, and a finite ``horizon_s``
(``CBFParams.horizon_s``) cuts the closest-approach search at tau = horizon_s.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from visafe.control.nominal import ActuationLimits

ESCAPE_OFFSETS_RAD = np.radians(np.arange(0.0, 360.0, 30.0))
"""(12,) escape courses of the turning backups relative to the intruder's course, rad."""
ARC_SAMPLES = 24
"""Samples per half turn of the two turning circles searched for the arcs' closest approach
(7.5 deg of turn apart), besides each arc's start and end."""
_OFFSETS = ESCAPE_OFFSETS_RAD.tolist()
_N_ESC = len(_OFFSETS)
_UNITS = [complex(math.cos(o), math.sin(o)) for o in _OFFSETS]  # e^{i offset}
_ESCAPES = tuple(zip(range(_N_ESC), _OFFSETS, _UNITS, strict=True))
_FIRST = operator.itemgetter(0)
_ARC_STEP = complex(math.cos(math.pi / ARC_SAMPLES), math.sin(math.pi / ARC_SAMPLES))
_ARC_STEP_RIGHT = _ARC_STEP.conjugate()
_N_OVER_PI = ARC_SAMPLES / math.pi
_NEWTON_STEPS = 12  # at most (bisection steps included); it stops once converged
_TWO_PI = 2.0 * math.pi


def wrap_turn(angle_rad: float) -> float:
    """The backup's turn to make, angle_rad wrapped to [-pi, pi), rad (pi turns left, -pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def own_displacement(
    tau_s: float,
    v_mps: float,
    chi_rad: float,
    chi_esc_rad: float | None,
    omega_rad_s: float,
    turn_sign: float = 0.0,
) -> tuple[float, float]:
    """Ownship displacement (N, E), m, tau_s seconds into the backup toward chi_esc_rad.

    chi_esc_rad None is "hold the present course" (a straight line). omega_rad_s (> 0) is the
    course rate of the turn, Omega(v). turn_sign +1 / -1 keeps the turn's direction (for
    differences across the half-turn tie); 0 takes the short way (:func:`wrap_turn`).
    """
    if chi_esc_rad is None:
        return v_mps * tau_s * math.cos(chi_rad), v_mps * tau_s * math.sin(chi_rad)
    delta = wrap_turn(chi_esc_rad - chi_rad)
    if delta * turn_sign < 0.0:
        delta += math.copysign(_TWO_PI, turn_sign)
    t1 = abs(delta) / omega_rad_s
    ta = min(tau_s, t1)
    if t1 > 0.0:
        om = math.copysign(omega_rad_s, delta)
        pn = v_mps / om * (math.sin(chi_rad + om * ta) - math.sin(chi_rad))
        pe = v_mps / om * (math.cos(chi_rad) - math.cos(chi_rad + om * ta))
    else:
        pn = pe = 0.0
    if tau_s > t1:
        rest = v_mps * (tau_s - t1)
        pn += rest * math.cos(chi_esc_rad)
        pe += rest * math.sin(chi_esc_rad)
    return pn, pe


def closest_backup(
    d_m: float,
    theta_rad: float,
    v_mps: float,
    chi_rad: float,
    v_int_n_mps: float,
    v_int_e_mps: float,
    omega_rad_s: float,
    horizon_s: float = math.inf,
) -> tuple[float, float, float | None]:
    """The best backup and its closest approach: (d_min m, tau* s, chi_esc rad or None = hold).

    The best backup has the largest least range over 0 <= tau <= horizon_s (the first of
    equals: hold, then the escape courses in order); tau* is where that least range is reached
    (arc samples refined by Newton's method on p . p_dot, the straight part in closed form).
    A finite horizon_s cuts the straight parts (hold's line and each turn's line after its
    arc) at tau = horizon_s; the arcs are searched whole (horizon_s >= the longest turn,
    cbf.MIN_HORIZON_S).

    Plain floats and Python complex numbers N + iE, with a bound that skips most arcs: a
    turning backup's least range is at most U = min(d, its straight part's least range)
    (the arc starts at range d and ends where the straight part starts), so its arc samples
    are computed only when U could beat the best found so far (candidates visited in order
    of decreasing U). The answer is the exhaustive search's (every arc sampled).
    """
    r0n, r0e = d_m * math.cos(theta_rad), d_m * math.sin(theta_rad)
    vin, vie = v_int_n_mps, v_int_e_mps
    s0, c0 = math.sin(chi_rad), math.cos(chi_rad)
    # hold the present course: one straight line
    wn, we = vin - v_mps * c0, vie - v_mps * s0
    w2 = wn * wn + we * we
    tc = max(0.0, -(r0n * wn + r0e * we) / w2) if w2 > 0.0 else 0.0
    if tc > horizon_s:
        tc = horizon_s
    best_d2 = hold_d2 = (r0n + wn * tc) ** 2 + (r0e + we * tc) ** 2
    hold_d = math.sqrt(best_d2)
    # the turning backups' straight parts (closed form) and each one's bound U. Backup c turns
    # by delta_c = omega_c T1_c at omega_c = sign(delta_c) Omega; at tau = T1_c s the ownship
    # has moved (v / (i omega_c)) e^{i chi} (e^{i delta_c s} - 1), s in [0, 1] the arc's
    # fraction, so p(s) = r0 + v_int T1 s + k (e^{i delta s} - 1), k = i e0 copysign(v / Omega)
    chi_int = math.atan2(vie, vin)
    base = math.pi - chi_rad
    inv_om = 1.0 / omega_rad_s
    r0 = complex(r0n, r0e)
    v_int = complex(vin, vie)
    # e^{i chi_e} = e_int w_c (w_c = e^{i offset_c}): no trigonometry per candidate
    e_int = complex(math.cos(chi_int), math.sin(chi_int))
    e_rel = e_int * complex(c0, -s0)  # e^{i (chi_int - chi)}; e^{i delta_c} = e_rel w_c
    ke = (v_mps * inv_om) * (1j * complex(c0, s0))
    ve = v_mps * e_int
    finite = horizon_s < math.inf
    # delta_c = wrap(offset_c + chi_int - chi) = offset_c + y, less 2 pi where that is >= pi
    y = (chi_int + base) % _TWO_PI - math.pi
    pi = math.pi
    kn = -ke
    a_l, a_r = r0 - ke, r0 + ke  # z1 = r0 - k + v_int T1 + k e^{i delta}
    ke_rel = ke * e_rel
    bounds = []
    for c, off, unit in _ESCAPES:
        delta = off + y
        if delta >= pi:
            delta -= _TWO_PI
        if delta >= 0.0:
            t1 = delta * inv_om
            z1 = a_l + v_int * t1 + ke_rel * unit
            k = ke
        else:
            t1 = -delta * inv_om
            z1 = a_r + v_int * t1 - ke_rel * unit
            k = kn
        w = v_int - ve * unit
        wr, wi = w.real, w.imag
        dot = z1.real * wr + z1.imag * wi
        if dot < 0.0:  # closing at the arc's end: the straight part's closest approach
            tcc = dot / (wr * wr + wi * wi)
            if finite:
                lo_tc = t1 - horizon_s if t1 < horizon_s else 0.0
                if tcc < lo_tc:
                    tcc = lo_tc
            d_str = abs(z1 - w * tcc)
        else:
            tcc = 0.0
            d_str = abs(z1)
        bounds.append((d_str if d_str < d_m else d_m, c, delta, t1, k, z1, d_str, tcc))
    cands = bounds
    cands.sort(key=_FIRST, reverse=True)
    # the arcs: every left turn follows one circle and every right turn the other, each up to
    # its own T1, so each circle is sampled once at tau_j = j dt (dt = pi / (Omega N), N =
    # ARC_SAMPLES: 180 / N deg of turn apart), lazily, with running minima; a backup's arc
    # minimum is its circle's running minimum over the samples before its T1, its start
    # (range d) and its end (z1, exact)
    dt = math.pi * inv_om / ARC_SAMPLES
    v_dt = v_int * dt
    pmin_l: list[float] = [d_m]  # left circle: running minimum of the range up to sample j
    parg_l: list[int] = [0]  # and the sample where it is reached
    pmin_r: list[float] = [d_m]  # right circle
    parg_r: list[int] = [0]
    q_l, q_r = ke, -ke  # k e^{i omega tau_j} at the last sample taken
    bar, win = hold_d, None  # to beat: the hold backup, then the best turning backup
    for cand in cands:
        u_c, c = cand[0], cand[1]
        if u_c < bar:
            break
        if win is not None and u_c == bar and c > win[1]:
            continue
        _, _, delta, t1, _, z1, d_str, tcc = cand
        m = math.ceil(abs(delta) * _N_OVER_PI) - 1  # samples strictly inside the arc
        if m > ARC_SAMPLES - 1:
            m = ARC_SAMPLES - 1
        left = delta >= 0.0
        pmin, parg = (pmin_l, parg_l) if left else (pmin_r, parg_r)
        j = len(pmin)
        if j <= m:  # extend this circle's samples to m
            if left:
                a0, q, step = a_l, q_l, _ARC_STEP
            else:
                a0, q, step = a_r, q_r, _ARC_STEP_RIGHT
            a0 += v_dt * (j - 1)  # a0 + v_int tau_(j-1)
            dmin, jmin = pmin[-1], parg[-1]
            while j <= m:
                q *= step
                a0 += v_dt
                dj = abs(a0 + q)
                if dj < dmin:
                    dmin, jmin = dj, j
                pmin.append(dmin)
                parg.append(jmin)
                j += 1
            if left:
                q_l = q
            else:
                q_r = q
        if m > 0:
            d_arc, j_arc = pmin[m], parg[m]
        else:
            d_arc, j_arc = d_m, 0
        dz1 = abs(z1)
        if dz1 < d_arc:
            d_arc, j_arc = dz1, -1  # the arc's end
        d_min = d_arc if d_arc < d_str else d_str
        if win is None or d_min > win[0] or (d_min == win[0] and c < win[1]):
            win = (d_min, c, delta, t1, d_arc < d_str, j_arc, tcc)
            if d_min > bar:
                bar = d_min
    tau_s, chi_esc, on_arc = tc, None, False
    if win is not None and win[0] ** 2 > best_d2:
        d_min, c, delta_c, t1_c, on_arc, j_arc, tcc = win
        chi_esc = chi_int + _OFFSETS[c]
        if on_arc:
            tau_s = t1_c if j_arc < 0 else j_arc * dt
        else:
            tau_s = t1_c - tcc
        best_d2 = d_min**2
    d2_best = best_d2
    if on_arc:  # refine the arc's sampled minimum: Newton on g = p . p_dot in its bracket
        om_c, t_end = math.copysign(omega_rad_s, delta_c), t1_c
        lo, hi = max(0.0, tau_s - dt), min(t_end, tau_s + dt)
        kc = v_mps / om_c
        tau_sampled = tau_s
        # safeguarded: the bracket shrinks with g's sign (closing: the minimum lies later), and
        # where g is not convex here (dg <= 0, e.g. at the arc's start while the turn has yet
        # to stop the closing) or Newton leaves the bracket, the step bisects instead
        for _ in range(_NEWTON_STEPS):
            a_ = chi_rad + om_c * tau_s
            sa, ca = math.sin(a_), math.cos(a_)
            pn = r0n + vin * tau_s - kc * (sa - s0)
            pe = r0e + vie * tau_s - kc * (c0 - ca)
            qn, qe = vin - v_mps * ca, vie - v_mps * sa  # p_dot
            g = pn * qn + pe * qe
            if g < 0.0:
                lo = tau_s
            elif g > 0.0:
                hi = tau_s
            else:
                break
            dg = qn * qn + qe * qe + v_mps * om_c * (pn * sa - pe * ca)  # p_dot^2 + p . p_ddot
            newton = dg > 0.0
            nxt = tau_s - g / dg if newton else tau_s
            if not (newton and lo <= nxt <= hi):
                nxt = 0.5 * (lo + hi)
            if abs(nxt - tau_s) <= 1e-12 * (1.0 + tau_s):  # converged (or held at a bound)
                tau_s = nxt
                break
            tau_s = nxt
        a_ = chi_rad + om_c * tau_s
        pn = r0n + vin * tau_s - kc * (math.sin(a_) - s0)
        pe = r0e + vie * tau_s - kc * (c0 - math.cos(a_))
        if pn * pn + pe * pe < d2_best:
            d2_best = pn * pn + pe * pe
        else:  # Newton did not improve on the sample: keep it
            tau_s = tau_sampled
        if d2_best <= hold_d2:  # refined below the hold backup, which is exact: hold wins
            return hold_d, tc, None
    return math.sqrt(d2_best), tau_s, chi_esc


def displacement_gradient(
    tau_s: float, v_mps: float, chi_rad: float, chi_esc_rad: float | None, limits: ActuationLimits
) -> tuple[tuple[float, float], tuple[float, float]]:
    """dP/dv (s) and dP/dchi (m/rad) of :func:`own_displacement` at fixed tau_s, (N, E) each.

    Closed form. On the arc (ta = min(tau, T1), A = chi + omega ta, omega = +-Omega(v)):
    dP/dchi = (v / omega) [cos A - cos chi, sin A - sin chi]; dP/dv = (1 / omega - v omega' /
    omega^2) [sin A - sin chi, cos chi - cos A] + (v ta omega' / omega) [cos A, sin A], plus
    (tau - T1) [cos chi_e, sin chi_e] on the straight part. T1's own change drops out: the arc
    ends with the straight part's velocity. omega' = 0 where Omega = chi_dot_max, else
    -+a_lat / v^2 (one-sided at the kink). Hold: dP/dv = tau e(chi), dP/dchi = v tau e'(chi).
    """
    c0, s0 = math.cos(chi_rad), math.sin(chi_rad)
    if chi_esc_rad is None:
        return (tau_s * c0, tau_s * s0), (-v_mps * tau_s * s0, v_mps * tau_s * c0)
    omega = limits.chi_dot_limit(v_mps)
    delta = wrap_turn(chi_esc_rad - chi_rad)
    t1 = abs(delta) / omega
    ce, se = math.cos(chi_esc_rad), math.sin(chi_esc_rad)
    rest = max(tau_s - t1, 0.0)
    if t1 == 0.0:
        return (tau_s * ce, tau_s * se), (0.0, 0.0)
    om = math.copysign(omega, delta)
    d_om = 0.0
    if limits.a_lat_max_mps2 / max(v_mps, 1e-6) < limits.chi_dot_max_rad_s:
        d_om = -math.copysign(limits.a_lat_max_mps2 / max(v_mps, 1e-6) ** 2, delta)
    ta = min(tau_s, t1)
    ang = chi_rad + om * ta
    ca, sa = math.cos(ang), math.sin(ang)
    k1 = 1.0 / om - v_mps * d_om / (om * om)
    k2 = v_mps * ta * d_om / om
    pv = (k1 * (sa - s0) + k2 * ca + rest * ce, k1 * (c0 - ca) + k2 * sa + rest * se)
    k3 = v_mps / om
    pc = (k3 * (ca - c0), k3 * (sa - s0))
    return pv, pc


def backup_row_scalars(
    d_m: float,
    theta_rad: float,
    v_own_mps: float,
    chi_own_rad: float,
    v_int_n_mps: float,
    v_int_e_mps: float,
    lam: float,
    d_thr_m: float,
    limits: ActuationLimits,
    horizon_s: float = math.inf,
) -> tuple[float, float, float, float, float, float | None]:
    """The backup barrier's row for one intruder with plain floats (the filter's hot path).

    d_thr_m is the separation protected (the filter passes d_thr plus its margin, m);
    horizon_s the closest-approach horizon (inf = none), s.

    Returns:
        (h m, row0, row1, bound, tau* s, chi_esc rad or None): the condition is
        row0 u1 + row1 u2 >= bound, with h = d_thr - min_tau d_b* (h <= 0 safe).
    """
    omega = limits.chi_dot_limit(v_own_mps)
    d_min, tau_s, chi_esc = closest_backup(
        d_m, theta_rad, v_own_mps, chi_own_rad, v_int_n_mps, v_int_e_mps, omega, horizon_s
    )
    h = d_thr_m - d_min
    # the chosen backup's displacement P(tau*) and its derivatives dP/dv, dP/dchi at fixed
    # tau* in one pass (as own_displacement and displacement_gradient, sharing their terms)
    c0, s0 = math.cos(chi_own_rad), math.sin(chi_own_rad)
    v = v_own_mps
    if chi_esc is None:
        pn, pe = v * tau_s * c0, v * tau_s * s0
        pv_n, pv_e, pc_n, pc_e = tau_s * c0, tau_s * s0, -v * tau_s * s0, v * tau_s * c0
    else:
        delta = wrap_turn(chi_esc - chi_own_rad)
        t1 = abs(delta) / omega
        ce, se = math.cos(chi_esc), math.sin(chi_esc)
        if t1 == 0.0:
            pn, pe = v * tau_s * ce, v * tau_s * se
            pv_n, pv_e, pc_n, pc_e = tau_s * ce, tau_s * se, 0.0, 0.0
        else:
            om = math.copysign(omega, delta)
            ta = tau_s if tau_s < t1 else t1
            ang = chi_own_rad + om * ta
            ca, sa = math.cos(ang), math.sin(ang)
            rest = tau_s - t1 if tau_s > t1 else 0.0
            k3 = v / om
            pn = k3 * (sa - s0) + v * rest * ce
            pe = k3 * (c0 - ca) + v * rest * se
            d_om = 0.0
            vs = v if v > 1e-6 else 1e-6
            if limits.a_lat_max_mps2 / vs < limits.chi_dot_max_rad_s:
                d_om = -math.copysign(limits.a_lat_max_mps2 / (vs * vs), delta)
            k1 = 1.0 / om - v * d_om / (om * om)
            k2 = v * ta * d_om / om
            pv_n = k1 * (sa - s0) + k2 * ca + rest * ce
            pv_e = k1 * (c0 - ca) + k2 * sa + rest * se
            pc_n, pc_e = k3 * (ca - c0), k3 * (sa - s0)
    r0n, r0e = d_m * math.cos(theta_rad), d_m * math.sin(theta_rad)
    rn, re = r0n + v_int_n_mps * tau_s - pn, r0e + v_int_e_mps * tau_s - pe
    dist = math.hypot(rn, re)
    if dist > 0.0:
        en, ee = rn / dist, re / dist
    else:  # the backup passes through the intruder: any unit vector; the row is weak anyway
        en, ee = math.cos(theta_rad), math.sin(theta_rad)
    l_f = en * (v_int_n_mps - v * c0) + ee * (v_int_e_mps - v * s0)
    # d d / d v and d d / d chi at fixed tau*: d = |r0 + v_int tau - P|, so -e* . dP
    row0 = -(en * pv_n + ee * pv_e)
    row1 = -(en * pc_n + ee * pc_e)
    bound = lam * h - l_f
    return h, row0, row1, bound, tau_s, chi_esc


def backup_input(
    v_own_mps: float, chi_own_rad: float, chi_esc_rad: float | None, limits: ActuationLimits
) -> np.ndarray:
    """The backup controller's input now, u_b (2,) = [0, sign(wrap(chi_e - chi)) Omega(v)]."""
    if chi_esc_rad is None:
        return np.zeros(2)
    delta = wrap_turn(chi_esc_rad - chi_own_rad)
    if delta == 0.0:
        return np.zeros(2)
    return np.array([0.0, math.copysign(limits.chi_dot_limit(v_own_mps), delta)])
