"""The CBF-QP safety filter on OSQP (DESIGN.md section 5; the barriers: BARRIERS.md).

    min_u ||u - u_nom||^2   s.t.  row_i . u >= bound_i (one CBF row per intruder),
                                  u_min(v) <= u <= u_max(v) (the actuation box)

How it is solved, every control tick:

0. Screening (before anything else). Every number of the odometry and of every estimate
   passed in (confirmed or not) must be finite, and so must each confirmed intruder's CBF
   row; a confirmed intruder's range, as given and as propagated to the odometry's time,
   must be at least ``MIN_RANGE_M``. Otherwise the filter fails safe (below).
1. No confirmed estimate: u_safe = clip(u_nom, box), no solve (status "no_intruder").
2. u_c = clip(u_nom, box). If u_c satisfies every CBF row it is the QP's exact solution
   (the projection onto the box is the unconstrained-by-rows minimiser): u_safe = u_c, no
   solve (status "inactive", active False). With the nominal controller's own clipping
   u_c = u_nom, so u_safe = u_nom whenever the filter is inactive.
3. Zero rows. A row whose two coefficients are both below ``_ZERO_ROW`` in magnitude is set
   to exactly zero (r . u then moves by less than about 3e-9 anywhere in the box, the order
   of the feasibility tolerance): it is the ownship at rest (v_own = 0) with the line of
   sight perpendicular to its heading, where no input changes d_ddot. 0 . u >= bound is
   decided by the bound alone, without OSQP: bound <= 0 holds for every u (the row
   constrains nothing and is left out of the QP); bound > 0 holds for no u, and its
   violation, bound, is the same for every u, so the least-violating inputs are those the
   other rows leave (the whole box when it is alone) and of those the one nearest to u_nom,
   which is the relaxed QP's own answer (status "relaxed", feasible False, slack = bound).
4. Feasibility of {box} intersected with the other rows is decided exactly (one row: the
   row's maximum over the box, closed form; several rows: the 2-D polygon's candidate
   vertices). Feasible: the hard QP (2 variables, no slack) is solved (status "solved"),
   slack = 0. Infeasible: the relaxed QP with one slack per row,
   min 1/2 ||u - u_nom||^2 + w sum s_i, row_i . u + s_i >= bound_i, s_i >= 0, is solved
   (status "relaxed", feasible False) and the slack reported is the remaining violation
   bound_i - row_i . u_safe (> 0). The slack's weight is linear (an exact penalty): with w
   above the rows' multipliers the relaxed solution is the least-violating input in the box,
   and of those the nearest to u_nom, up to w's trade-off (a component whose row entry is
   below its box width / w stops short of its extreme); a quadratic weight as heavy as that
   made OSQP's ADMM stall (20000 iterations at w = 1e4). So the slack is non-zero exactly
   when the condition cannot hold inside the box. When every row is violated everywhere in
   the box (a single infeasible row always is), the relaxed objective is the quadratic
   1/2 |u - u_nom|^2 - w sum row_i . u + const on the whole box, and its exact minimiser
   clip(u_nom + w sum row_i) (normalised rows) is the answer, without OSQP.
   OSQP is capped at 2000 iterations (about 1 ms); when it stops short it is retried once
   from a cold start (a warm start from a very different problem can stall ADMM), and should
   that stop short too (ADMM is slow in a thin wedge between two nearly opposite rows, or at
   a degenerate corner of the box) the 2-D problem is solved exactly by enumeration instead
   (``_fallback``) and the status says so ("solved_fallback:..." / "relaxed_fallback:...").
   So the answer does not depend on the route, which depends on the warm-start history of
   the shared problems (and on OSQP's adapted step size): hard answers agree to OSQP's
   polished accuracy (about 1e-12 measured), relaxed answers to OSQP's tolerance, which is
   relative to w there (a few 1e-5 at w = 1e6 where OSQP solves them).

Fail-safe. When the screening fails the filter cannot tell where the threat is, so it
returns a defined conservative command instead of certifying u_nom: the fail-safe target

    u_fs = [v_dot_lo(v), 0]

the box's least speed rate at the measured ground speed v (the hardest braking the box
allows; at or below v_min it is the least acceleration that brings the speed back into
range) and no change of course. Why this command: slowing down lowers the closure rate
against any intruder ahead or crossing (the encounters this filter is built for), shortens
the distance flown on bad numbers and buys the fusion time to recover, and a multirotor's
natural safe state is the hover; holding the course keeps the flight path predictable for
the pilot and for the other aircraft (a turn chosen from bad numbers can turn into the
threat) and keeps the cameras, which look along the course, on the sector they were
watching. It does not help against an intruder overtaking from behind; no single command is
safe against an unknown geometry. This is what a flight-test engineer expects of a filter
that has lost its inputs: decelerate, hold, and say so. The status names the cause:

- "fail_safe:nonfinite_odometry": a non-finite number anywhere in the odometry. The
  odometry is the reference of every row (own velocity, course, the estimates' propagation),
  so no row is built: u_safe = u_fs with v the odometry's horizontal speed, or, when that
  speed is itself not finite, u_safe = [v_dot_min_mps2, 0] (the box's least speed rate at
  any speed). u_nom is not needed (the nominal controller fed the same odometry gives NaN).
- "fail_safe:nonfinite_estimate": a non-finite number anywhere in an estimate (a broken
  fusion upstream, whether or not that track is confirmed), or a confirmed intruder whose
  CBF row is not finite (numbers so large that the row overflows; likewise, numbers so large
  that their sum overflows count as non-finite).
- "fail_safe:range_below_min": a confirmed intruder at a range below ``MIN_RANGE_M``,
  d <= 0 included, as given or as propagated: the line of sight, and so the CBF row, is not
  defined (d = 0) or is dominated by rounding (b = w^2 / d, n d^(n-1) d_dot grow without
  bound): the intruder is on the ownship, the maximum threat. It is not clamped to a row.

  For the two estimate causes, the offending estimates get no row; the good confirmed
  estimates keep theirs, and u_fs replaces u_nom as the QP's target: u_safe is the input
  nearest to brake-and-hold that keeps every trustworthy CBF condition (it may turn away
  from a good track; steps 2-4 with u_nom := u_fs; feasible and slack as there). In every
  fail-safe case active is True (u_nom was not certified) and u_nom is reported as given.
  When both estimate causes occur, "nonfinite_estimate" is reported.

Both QPs are set up once at construction with a fixed sparsity pattern (max_intruders rows;
unused rows have zero coefficients and bounds -inf) and are updated (q, A values, l, u) and
warm-started each call. The rows are normalised to unit length inside the QPs (the solution
does not change; the slack weight then acts on a violation measured in u's units).

The rows come from the barrier chosen at construction (:data:`CBF_VARIANTS`): the paper's
(:func:`visafe.control.cbf.cbf_row_scalars`) or the input-aware backup-manoeuvre barrier
(:func:`visafe.control.backup_cbf.backup_row_scalars`, feasible wherever its h <= 0 under the
conditions in BARRIERS.md). Everything else (screening, fail-safe, the QPs) is the same.

An estimate older than the odometry is propagated to the odometry's time with the relative
velocity (at most ``max_extrapolation_s``); more confirmed intruders than ``max_intruders``
keep the ``max_intruders`` with the largest h (the most threatening).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields

import numpy as np
import osqp
import scipy.sparse as sp

from visafe.control.backup_cbf import backup_row_scalars
from visafe.control.cbf import CBFParams, cbf_row_scalars
from visafe.control.errors import ControlError
from visafe.control.nominal import _SPEED_FOR_COURSE_MPS, ActuationLimits
from visafe.types import IntruderEstimate, Odometry

_INF = 1e30  # OSQP_INFTY
_FEAS_TOL = 1e-9  # feasibility tolerance on a normalised row, units of u
_ZERO_ROW = 1e-9  # a row with both |coefficients| below this is zero (module step 3)

MIN_RANGE_M = 1e-3
"""Least range of a confirmed intruder with a CBF row, m; below it the filter fails safe."""
CBF_VARIANTS = ("paper", "backup")
"""The barriers the filter can certify against: "paper" (h = c + d_thr^n - d^n - k d_dot,
:mod:`visafe.control.cbf`) and "backup" (the input-aware backup-manoeuvre barrier,
:mod:`visafe.control.backup_cbf`); the derivations side by side are in BARRIERS.md."""
FAIL_SAFE_NONFINITE_ODOMETRY = "fail_safe:nonfinite_odometry"
FAIL_SAFE_NONFINITE_ESTIMATE = "fail_safe:nonfinite_estimate"
FAIL_SAFE_RANGE_BELOW_MIN = "fail_safe:range_below_min"
FAIL_SAFE_STATUSES = (
    FAIL_SAFE_NONFINITE_ODOMETRY,
    FAIL_SAFE_NONFINITE_ESTIMATE,
    FAIL_SAFE_RANGE_BELOW_MIN,
)
"""The fail-safe statuses (module docstring); each starts with "fail_safe:"."""
_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False
_EMPTY_ROWS = np.zeros((0, 2))
_EMPTY_ROWS.flags.writeable = False


@dataclass(frozen=True)
class CertifiedCommand:
    """The safety filter's answer for one control tick.

    Attributes:
        u_safe: (2,) certified input [v_dot m/s^2, chi_dot rad/s].
        u_nom: (2,) the nominal input it was given.
        track_ids: ids of the intruders with a CBF row, in row order (m of them).
        h: (m,) barrier value per intruder (<= 0 safe): units of d^n for the "paper" barrier,
            m for "backup" (d_thr minus the best backup manoeuvre's closest approach).
        h_max: largest h (nan without intruders).
        cbf_row: (m, 2) row coefficients per intruder ("paper": k a; "backup": L_g H).
        cbf_bound: (m,) the rows' lower bounds ("paper": lam h - n d^(n-1) d_dot - k b;
            "backup": lam h - L_f H).
        margin: (m,) row . u_safe - bound (>= 0 where the condition holds).
        slack: (m,) violation bound - row . u_safe left by the relaxed QP; zeros when feasible.
        active: True when u_nom (clipped to the box) violated a CBF row, so u_safe was solved,
            and in every fail-safe case (u_nom was not certified).
        feasible: False when the CBF condition cannot hold inside the box (relaxed solve).
        solve_time_s: wall time of the QP update(s) and solve(s), s (0 without a solve).
        status: "no_intruder", "inactive", "solved", "relaxed"; "solved_fallback:<osqp status>"
            / "relaxed_fallback:<osqp status>" when OSQP stopped short and the 2-D problem was
            solved by enumeration instead (see ``_fallback``); one of
            :data:`FAIL_SAFE_STATUSES` when the filter failed safe (see the module).
    """

    u_safe: np.ndarray
    u_nom: np.ndarray
    track_ids: tuple[int, ...]
    h: np.ndarray
    h_max: float
    cbf_row: np.ndarray
    cbf_bound: np.ndarray
    margin: np.ndarray
    slack: np.ndarray
    active: bool
    feasible: bool
    solve_time_s: float
    status: str


def _certified(**fields: object) -> CertifiedCommand:
    """Build a CertifiedCommand without the frozen dataclass's per-field __setattr__.

    The generated frozen __init__ sets each of the 13 fields through object.__setattr__,
    which cost 19 us per call on the loaded 2-core build machine (plain class: 3 us), a
    third of the certify budget. The instance is the same (same fields, eq, repr, still
    frozen); the unit tests check the field names match the dataclass's. In the compiled build
    (mypyc) CertifiedCommand is a native class without an instance ``__dict__``, whose own
    __init__ is the fast one: it is called instead.
    """
    if _NATIVE_CERTIFIED:
        return CertifiedCommand(**fields)  # type: ignore[arg-type]
    obj = object.__new__(CertifiedCommand)
    obj.__dict__.update(fields)
    return obj


_NATIVE_CERTIFIED = hasattr(CertifiedCommand, "__mypyc_attrs__")
"""True when CertifiedCommand is a mypyc native class (the compiled build)."""


def _without_rows(u_safe: np.ndarray, u_nom: np.ndarray, active: bool, status: str) -> CertifiedCommand:
    """The answer of a tick with no CBF row: u_safe (2,) as given, nothing solved."""
    return _certified(
        u_safe=u_safe,
        u_nom=u_nom,
        track_ids=(),
        h=_EMPTY,
        h_max=math.nan,
        cbf_row=_EMPTY_ROWS,
        cbf_bound=_EMPTY,
        margin=_EMPTY,
        slack=_EMPTY,
        active=active,
        feasible=True,
        solve_time_s=0.0,
        status=status,
    )


def _csc_with_pattern(
    rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Build a CSC matrix with these structural entries (value 1); also each entry's data index."""
    order = np.lexsort((rows, cols))
    r, c = rows[order], cols[order]
    indptr = np.zeros(shape[1] + 1, dtype=np.int64)
    np.add.at(indptr, c + 1, 1)
    indptr = np.cumsum(indptr)
    mat = sp.csc_matrix((np.ones(len(r)), r.astype(np.int64), indptr), shape=shape)
    where = np.empty(len(rows), dtype=np.int64)
    where[order] = np.arange(len(rows))
    return mat, where


def _max_over_box(row: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Return the maximum of row . u over lo <= u <= hi."""
    return float(max(row[0] * lo[0], row[0] * hi[0]) + max(row[1] * lo[1], row[1] * hi[1]))


def feasible_in_box(rows: np.ndarray, bounds: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether some u in [lo, hi] (2,) satisfies rows (m, 2) . u >= bounds (m,), rows unit length.

    Exact up to ``_FEAS_TOL``: a non-empty bounded polygon has a vertex where two of its edge
    lines meet, so checking every pairwise intersection of the box's and the rows' lines decides.
    """
    m = rows.shape[0]
    if m == 1:
        return _max_over_box(rows[0], lo, hi) >= bounds[0] - _FEAS_TOL
    # lines n . u = c: box edges (as >= constraints) and the rows
    normals = np.vstack([rows, [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]])
    offsets = np.concatenate([bounds, [lo[0], -hi[0], lo[1], -hi[1]]])
    i, j = np.triu_indices(len(offsets), k=1)
    det = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    x = (offsets[i] * normals[j, 1] - offsets[j] * normals[i, 1]) / det
    y = (normals[i, 0] * offsets[j] - normals[j, 0] * offsets[i]) / det
    pts = np.stack([x, y], axis=1)
    slack = pts @ normals.T - offsets  # (p, m+4)
    return bool(np.any(np.all(slack >= -_FEAS_TOL * 10.0, axis=1)))


class SafetyFilter:
    """The CBF-QP safety filter, set up once and called every control tick (see the module)."""

    def __init__(
        self,
        params: CBFParams | None = None,
        limits: ActuationLimits | None = None,
        max_intruders: int = 4,
        slack_weight: float = 1e6,
        eps: float = 1e-8,
        max_extrapolation_s: float = 0.5,
        variant: str = "paper",
    ) -> None:
        """Build both QPs.

        Args:
            params: barrier parameters (default CBFParams()).
            limits: actuation box (default ActuationLimits()).
            max_intruders: number of CBF rows (>= 1).
            slack_weight: linear weight w of sum s_i in the relaxed QP (normalised rows, > 0).
            eps: OSQP's eps_abs and eps_rel (solutions are also polished).
            max_extrapolation_s: longest propagation of an estimate to the odometry's time, s.
            variant: the barrier, one of :data:`CBF_VARIANTS`. "paper" uses every field of
                params; "backup" uses params.d_thr_m, margin_m, horizon_s and lam (its h is in metres) and
                the limits' course-rate bound (its backup manoeuvres turn at it).
        """
        if variant not in CBF_VARIANTS:
            raise ControlError(
                f"SafetyFilter: variant must be one of {', '.join(CBF_VARIANTS)}, got {variant!r}"
            )
        if not (isinstance(max_intruders, int) and max_intruders >= 1):
            raise ControlError(
                f"SafetyFilter: max_intruders must be an int >= 1, got {max_intruders}"
            )
        if not slack_weight > 0.0:
            raise ControlError(f"SafetyFilter: slack_weight must be > 0, got {slack_weight}")
        if not eps > 0.0:
            raise ControlError(f"SafetyFilter: eps must be > 0, got {eps}")
        if not max_extrapolation_s >= 0.0:
            raise ControlError(
                f"SafetyFilter: max_extrapolation_s must be >= 0, got {max_extrapolation_s}"
            )
        self.params = params if params is not None else CBFParams()
        self.limits = limits if limits is not None else ActuationLimits()
        self.max_intruders = max_intruders
        self.slack_weight = float(slack_weight)
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.variant = variant
        self._backup = variant == "backup"
        # the backup barrier's protected separation (d_thr + margin, m) and horizon (s)
        self._backup_d_m = self.params.d_thr_m + self.params.margin_m
        self._backup_horizon_s = self.params.horizon_s or math.inf
        m = max_intruders
        settings = {
            "verbose": False,
            "eps_abs": eps,
            "eps_rel": eps,
            "eps_prim_inf": 1e-9,
            "eps_dual_inf": 1e-9,
            "polishing": True,
            "warm_starting": True,
            "max_iter": 2000,
        }

        # hard QP: x = u (2); rows: m CBF rows, then the 2 box rows
        rr = np.concatenate([np.repeat(np.arange(m), 2), [m, m + 1]])
        cc = np.concatenate([np.tile([0, 1], m), [0, 1]])
        a_hard, where = _csc_with_pattern(rr, cc, (m + 2, 2))
        self._hard = _QP(
            sp.csc_matrix(np.eye(2)),
            np.zeros(2),
            a_hard,
            where[: 2 * m],
            np.concatenate([np.full(m, -_INF), [-1.0, -1.0]]),
            np.concatenate([np.full(m, _INF), [1.0, 1.0]]),
            settings,
        )

        # relaxed QP: x = [u (2), s (m)]; rows: m CBF rows (+ s_i), 2 box rows, m slack rows;
        # cost 1/2 |u|^2 - u_nom . u + w sum s_i
        rr = np.concatenate(
            [np.repeat(np.arange(m), 2), np.arange(m), [m, m + 1], m + 2 + np.arange(m)]
        )
        cc = np.concatenate([np.tile([0, 1], m), 2 + np.arange(m), [0, 1], 2 + np.arange(m)])
        a_rel, where = _csc_with_pattern(rr, cc, (2 * m + 2, m + 2))
        p_rel = sp.csc_matrix(
            (np.ones(2), np.array([0, 1]), np.array([0, 1, 2] + [2] * m)), shape=(m + 2, m + 2)
        )
        self._rel = _QP(
            p_rel,
            np.concatenate([np.zeros(2), np.full(m, self.slack_weight)]),
            a_rel,
            where[: 2 * m],
            np.concatenate([np.full(m, -_INF), [-1.0, -1.0], np.zeros(m)]),
            np.concatenate([np.full(m, _INF), [1.0, 1.0], np.full(m, _INF)]),
            settings,
        )

    # ------------------------------------------------------------------ the filter
    def _rows(
        self,
        estimates: Sequence[IntruderEstimate],
        odometry: Odometry,
        v_own: float,
        chi_own: float,
    ) -> tuple[list[tuple[float, float, float, float, int]], str]:
        """Rows (h, row0, row1, bound, track_id) at the odometry's time, and the fail-safe cause.

        The cause is "" or a fail-safe status (module docstring); the estimates that caused it
        have no row. The odometry has been screened already.
        """
        vn, ve = odometry.v_ned[:2].tolist()
        t_odo = float(odometry.time_s)
        out = []
        fail = ""
        for est in estimates:
            v_int = est.v_int_ne.tolist()
            d, th, t_est = est.d_m, est.theta_rad, est.time_s
            # one sum screens every number: NaN and inf propagate through it
            if not math.isfinite(
                d + th + t_est + est.d_dot_mps + est.theta_dot_rad_s + est.chi_int_rad
                + est.dz_m + sum(v_int)
            ):
                fail = FAIL_SAFE_NONFINITE_ESTIMATE
                continue
            if not est.confirmed:
                continue
            d, th = float(d), float(th)
            vin, vie = v_int[0], v_int[1]
            dt = t_odo - float(t_est)
            if dt > 0.0 and d >= MIN_RANGE_M:
                dt = min(dt, self.max_extrapolation_s)
                pn = d * math.cos(th) + (vin - vn) * dt
                pe = d * math.sin(th) + (vie - ve) * dt
                d, th = math.hypot(pn, pe), math.atan2(pe, pn)
            if not d >= MIN_RANGE_M:  # on the ownship (d <= 0 included): no line of sight
                fail = fail or FAIL_SAFE_RANGE_BELOW_MIN
                continue
            if self._backup:
                h, r0, r1, bnd, _, _ = backup_row_scalars(
                    d, th, v_own, chi_own, vin, vie, self.params.lam, self._backup_d_m,
                    self.limits, self._backup_horizon_s,
                )
            else:
                h, _, _, r0, r1, bnd = cbf_row_scalars(
                    d, th, v_own, chi_own, vin, vie, self.params
                )
            if not math.isfinite(h + r0 + r1 + bnd):
                fail = FAIL_SAFE_NONFINITE_ESTIMATE
                continue
            if abs(r0) < _ZERO_ROW and abs(r1) < _ZERO_ROW:
                r0 = r1 = 0.0
            out.append((h, r0, r1, bnd, int(est.track_id)))
        if len(out) > self.max_intruders:
            out.sort(key=lambda r: -r[0])
            del out[self.max_intruders :]
        return out, fail

    def certify(
        self, estimates: Sequence[IntruderEstimate], odometry: Odometry, u_nom: np.ndarray
    ) -> CertifiedCommand:
        """Certify u_nom (2,) = [v_dot m/s^2, chi_dot rad/s] against the confirmed estimates.

        Raises ControlError when u_nom is not of shape (2,), or not finite while the odometry
        is (a caller's error); every non-finite estimate or odometry gives a fail-safe command
        instead (module docstring).
        """
        u_nom = np.array(u_nom, dtype=float)
        if u_nom.shape != (2,):
            raise ControlError(
                f"SafetyFilter.certify: u_nom must be finite, shape (2,), got {u_nom}"
            )
        v, p = odometry.v_ned.tolist(), odometry.p_ned.tolist()
        e, om = odometry.euler_rad.tolist(), odometry.omega_body.tolist()
        vn, ve = v[0], v[1]
        v_own = math.hypot(vn, ve)
        # one sum screens every number of the odometry: NaN and inf propagate through it
        if not math.isfinite(
            odometry.time_s + v[0] + v[1] + v[2] + p[0] + p[1] + p[2]
            + e[0] + e[1] + e[2] + om[0] + om[1] + om[2]
        ):
            if math.isfinite(v_own):
                lo, _, w = self.limits.box_scalars(v_own)
            else:
                lo, w = self.limits.v_dot_min_mps2, self.limits.chi_dot_max_rad_s
            return self._fail_safe([], u_nom, (lo, lo, -w, w), FAIL_SAFE_NONFINITE_ODOMETRY)
        u0, u1 = u_nom.tolist()
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise ControlError(
                f"SafetyFilter.certify: u_nom must be finite, shape (2,), got {u_nom}"
            )
        if v_own < _SPEED_FOR_COURSE_MPS:
            chi_own = e[2]
        else:
            chi_own = math.atan2(ve, vn)
        rows, fail = self._rows(estimates, odometry, v_own, chi_own)
        lo, hi, w = self.limits.box_scalars(v_own)
        if fail:
            return self._fail_safe(rows, u_nom, (lo, hi, -w, w), fail)
        if not rows:
            u_safe = np.array([min(max(u0, lo), hi), min(max(u1, -w), w)])
            return _without_rows(u_safe, u_nom, active=False, status="no_intruder")
        return self._filter(rows, u_nom, (lo, hi, -w, w))

    def _fail_safe(
        self,
        rows: list[tuple[float, float, float, float, int]],
        u_nom: np.ndarray,
        box: tuple[float, float, float, float],
        status: str,
    ) -> CertifiedCommand:
        """Return the fail-safe command (module docstring) with status ``status``, active True.

        u_fs = [box[0], 0] (the box's least v_dot, no course change), certified against the
        trustworthy rows (h, row0, row1, bound, id) when there are any; box is
        (v_dot_lo, v_dot_hi, chi_dot_lo, chi_dot_hi), [m/s^2, rad/s].
        """
        target = np.array([box[0], 0.0])
        if not rows:
            return _without_rows(target, u_nom, active=True, status=status)
        res = self._filter(rows, target, box)
        fields = {f.name: getattr(res, f.name) for f in dataclass_fields(res)}  # no vars(): slots
        fields.update(u_nom=u_nom, active=True, status=status)
        return _certified(**fields)

    def solve_qp(
        self,
        rows: np.ndarray,
        bounds: np.ndarray,
        u_nom: np.ndarray,
        u_min: np.ndarray,
        u_max: np.ndarray,
    ) -> CertifiedCommand:
        """Solve the filter's QP alone: min |u - u_nom|^2, rows (m, 2) . u >= bounds (m,), box.

        For tests and tools; ``certify`` builds the rows from the estimates and calls the same
        code. The result's h is nan and its track ids are 0..m-1. Every input must be finite
        (ControlError otherwise); rows below the zero threshold are zero (module step 3).
        """
        rows = np.asarray(rows, dtype=float).reshape(-1, 2)
        bounds = np.asarray(bounds, dtype=float).reshape(-1)
        if not 1 <= rows.shape[0] <= self.max_intruders or bounds.shape != (rows.shape[0],):
            raise ControlError(
                f"SafetyFilter.solve_qp: need 1..{self.max_intruders} rows (m, 2) and bounds "
                f"(m,), got {rows.shape} and {bounds.shape}"
            )
        for name, val in (("rows", rows), ("bounds", bounds), ("u_nom", u_nom),
                          ("u_min", u_min), ("u_max", u_max)):
            if not np.all(np.isfinite(np.asarray(val, dtype=float))):
                raise ControlError(f"SafetyFilter.solve_qp: {name} must be finite, got {val}")
        if not np.all(np.asarray(u_min) <= np.asarray(u_max)):
            raise ControlError(f"SafetyFilter.solve_qp: need u_min <= u_max, got {u_min}, {u_max}")
        lst = [
            (math.nan, 0.0, 0.0, float(b), i)
            if abs(r[0]) < _ZERO_ROW and abs(r[1]) < _ZERO_ROW
            else (math.nan, float(r[0]), float(r[1]), float(b), i)
            for i, (r, b) in enumerate(zip(rows, bounds, strict=True))
        ]
        box = (float(u_min[0]), float(u_max[0]), float(u_min[1]), float(u_max[1]))
        return self._filter(lst, np.array(u_nom, dtype=float), box)

    def _filter(
        self,
        rows: list[tuple[float, float, float, float, int]],
        u_nom: np.ndarray,
        box: tuple[float, float, float, float],
    ) -> CertifiedCommand:
        """Run steps 2-4 of the module docstring for rows (h, row0, row1, bound, id)."""
        lo0, hi0, lo1, hi1 = box
        u0, u1 = float(u_nom[0]), float(u_nom[1])
        c0, c1 = min(max(u0, lo0), hi0), min(max(u1, lo1), hi1)
        for _, r0, r1, bnd, _ in rows:
            if r0 * c0 + r1 * c1 < bnd:
                break
        else:
            return self._result(rows, u_nom, c0, c1, False, True, 0.0, "inactive")

        t0 = time.perf_counter()
        rows_n = []
        zero_violated = False  # a zero row with bound > 0: violated by bound, whatever u is
        for _, r0, r1, bnd, _ in rows:
            if r0 == 0.0 and r1 == 0.0:  # a zero row (module step 3): no OSQP
                zero_violated = zero_violated or bnd > 0.0
                continue
            nrm = math.hypot(r0, r1)
            rows_n.append((r0 / nrm, r1 / nrm, bnd / nrm))
        if not rows_n:  # only zero rows, one violated: every u violates it equally
            solve_time = time.perf_counter() - t0
            return self._result(rows, u_nom, c0, c1, True, False, solve_time, "relaxed")
        if len(rows_n) == 1:
            r0, r1, bnd = rows_n[0]
            best = max(r0 * lo0, r0 * hi0) + max(r1 * lo1, r1 * hi1)
            hard = best >= bnd - _FEAS_TOL
        else:
            arr = np.array(rows_n)
            hard = feasible_in_box(
                arr[:, :2], arr[:, 2], np.array([lo0, lo1]), np.array([hi0, hi1])
            )
        if hard:  # the rows with a normal can hold together: the hard QP
            x, status = self._solve(self._hard, rows_n, box, u0, u1)
            if status != "solved":  # ADMM too slow (a thin wedge of several rows): exact 2-D
                x = _fallback(rows_n, box, u0, u1, False, self.slack_weight)
                if x is None:  # numerically borderline: relax instead
                    hard = False
                else:
                    status = f"solved_fallback:{status}"
        if not hard:
            # every row violated everywhere in the box (one infeasible row always is): the
            # relaxed objective is the quadratic 1/2 |u - u_nom|^2 - w sum r_i . u + const on
            # the whole box, minimised exactly by clip(u_nom + w sum r_i)
            w = self.slack_weight
            g0, g1, everywhere = u0, u1, True
            for r0, r1, bnd in rows_n:
                if max(r0 * lo0, r0 * hi0) + max(r1 * lo1, r1 * hi1) >= bnd - _FEAS_TOL:
                    everywhere = False
                    break
                g0, g1 = g0 + w * r0, g1 + w * r1
            if everywhere:
                x, status = (g0, g1), "relaxed"
            else:
                x, status = self._solve(self._rel, rows_n, box, u0, u1)
                if status == "solved":
                    status = "relaxed"
                else:
                    x = _fallback(rows_n, box, u0, u1, True, self.slack_weight)
                    status = f"relaxed_fallback:{status}"
        feasible = hard and not zero_violated
        if hard and zero_violated:  # the other rows' exact answer, but a row is violated
            status = "relaxed" if status == "solved" else "relaxed_" + status[len("solved_") :]
        solve_time = time.perf_counter() - t0
        s0, s1 = min(max(float(x[0]), lo0), hi0), min(max(float(x[1]), lo1), hi1)
        return self._result(rows, u_nom, s0, s1, True, feasible, solve_time, status)

    @staticmethod
    def _result(
        rows: list[tuple[float, float, float, float, int]],
        u_nom: np.ndarray,
        s0: float,
        s1: float,
        active: bool,
        feasible: bool,
        solve_time: float,
        status: str,
    ) -> CertifiedCommand:
        if feasible:
            table = np.array(
                [(h, r0, r1, bnd, r0 * s0 + r1 * s1 - bnd, 0.0) for h, r0, r1, bnd, _ in rows]
            )
        else:
            table = np.array(
                [
                    (h, r0, r1, bnd, mg, -mg if mg < 0.0 else 0.0)
                    for h, r0, r1, bnd, _ in rows
                    for mg in (r0 * s0 + r1 * s1 - bnd,)
                ]
            )
        # one allocation; the fields are read-only views of it
        table.flags.writeable = False
        return _certified(
            u_safe=np.array([s0, s1]),
            u_nom=u_nom,
            track_ids=tuple(r[4] for r in rows),
            h=table[:, 0],
            h_max=max(r[0] for r in rows),
            cbf_row=table[:, 1:3],
            cbf_bound=table[:, 3],
            margin=table[:, 4],
            slack=table[:, 5],
            active=active,
            feasible=feasible,
            solve_time_s=solve_time,
            status=status,
        )

    def _solve(
        self,
        qp: _QP,
        rows_n: list[tuple[float, float, float]],
        box: tuple[float, float, float, float],
        u0: float,
        u1: float,
    ) -> tuple[np.ndarray, str]:
        """Load the normalised rows, the box and u_nom into qp and solve it."""
        mi, m = self.max_intruders, len(rows_n)
        ax, idx, lvec, uvec = qp.ax, qp.row_idx, qp.l, qp.u
        for i, (r0, r1, bnd) in enumerate(rows_n):
            ax[idx[2 * i]] = r0
            ax[idx[2 * i + 1]] = r1
            lvec[i] = bnd
        for i in range(m, qp.loaded):
            ax[idx[2 * i]] = 0.0
            ax[idx[2 * i + 1]] = 0.0
            lvec[i] = -_INF
        qp.loaded = m
        lvec[mi], uvec[mi], lvec[mi + 1], uvec[mi + 1] = box
        qp.q[0], qp.q[1] = -u0, -u1
        return qp.solve()


def _fallback(
    rows_n: list[tuple[float, float, float]],
    box: tuple[float, float, float, float],
    u0: float,
    u1: float,
    relaxed: bool,
    slack_weight: float,
) -> np.ndarray | None:
    """Solve the 2-D problem exactly by enumeration when OSQP stops short (max_iter); rare.

    rows_n: (r0, r1, bound) per row, unit normals; box: (v_dot_lo, v_dot_hi, chi_dot_lo,
    chi_dot_hi); (u0, u1): u_nom. Both problems are strictly convex, so their optimum is one
    of finitely many candidates, and the best candidate is the exact optimum:

    Hard (relaxed False): min |u - u_nom|^2 over the rows and the box. The optimum is u_nom
    clipped, u_nom's projection onto one constraint line (rows and box edges), or a vertex
    where two of those lines meet; the nearest feasible candidate. None when none is.

    Relaxed: min 1/2 |u - u_nom|^2 + w sum_i max(0, bound_i - r_i . u) over the box, the
    relaxed QP with its slacks eliminated (w = slack_weight). With V the rows violated at the
    optimum and L those it lies on, the optimum minimises 1/2 |u - g_V|^2, g_V = u_nom + w
    sum_V r_i, over {r_i . u = bound_i, i in L} and the box: g_V clipped, g_V's projection onto
    one row's line, or a vertex (two lines, rows or box edges). Every subset V (at most 2^m,
    m <= max_intruders) gives its candidates; the one with the least objective is the optimum.
    So the fallback returns the relaxed QP's own answer, not an approximation of it.
    """
    lo0, hi0, lo1, hi1 = box
    m = len(rows_n)
    normals = np.array([(r0, r1) for r0, r1, _ in rows_n] + [(1, 0), (-1, 0), (0, 1), (0, -1)])
    offsets = np.array([b for _, _, b in rows_n] + [lo0, -hi0, lo1, -hi1])
    u = np.array([u0, u1])
    lo, hi = np.array([lo0, lo1]), np.array([hi0, hi1])
    if relaxed:  # g_V for every subset V of the rows (V empty: u_nom)
        subsets = (np.arange(2**m)[:, None] >> np.arange(m)) & 1
        targets = u + slack_weight * (subsets @ normals[:m])
        lines = normals[:m], offsets[:m]
    else:
        targets = u[None, :]
        lines = normals, offsets
    cands = [np.clip(targets, lo, hi)]
    for nv, c in zip(*lines, strict=True):  # projections onto each line (unit normals)
        cands.append(targets + (c - targets @ nv)[:, None] * nv)
    i, j = np.triu_indices(len(offsets), k=1)  # vertices: box corners included
    det = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    x = (offsets[i] * normals[j, 1] - offsets[j] * normals[i, 1]) / det
    y = (normals[i, 0] * offsets[j] - normals[j, 0] * offsets[i]) / det
    cands.append(np.stack([x, y], axis=1))
    pts = np.vstack(cands)
    pts = pts[np.all((pts >= lo - 1e-9) & (pts <= hi + 1e-9), axis=1)]
    pts = np.clip(pts, lo, hi)
    margins = pts @ normals[:m].T - offsets[:m]
    dist = np.sum((pts - u) ** 2, axis=1)
    if not relaxed:
        feas = np.all(margins >= -10.0 * _FEAS_TOL, axis=1)
        if not np.any(feas):
            return None
        return pts[feas][np.argmin(dist[feas])]
    cost = 0.5 * dist + slack_weight * np.sum(np.maximum(-margins, 0.0), axis=1)
    return pts[np.argmin(cost)]


class _QP:
    """One OSQP problem with a fixed sparsity pattern and its data buffers (q, l, u, A's values).

    ``row_idx[2 i + j]`` is the index in A's data of CBF row i, column j; ``loaded`` is how many
    CBF rows hold values. ``solve`` calls the compiled solver behind ``osqp.OSQP`` directly
    (``update_data_vec``, ``update_data_mat``, ``solve``): osqp 1.x's Python wrapper adds
    about 100 us of bookkeeping per update + solve here (derivative caches, an info
    namespace), twice the whole budget. Falls back to the public API without ``_solver``.
    """

    def __init__(
        self,
        P: sp.csc_matrix,
        q: np.ndarray,
        A: sp.csc_matrix,
        row_idx: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        settings: dict[str, float | bool | int],
    ) -> None:
        self.q, self.l, self.u = q.copy(), lb.copy(), ub.copy()
        self.ax = A.data.copy()
        self.ax[row_idx] = 0.0
        self.row_idx = [int(i) for i in row_idx]  # plain ints: cheap scalar indexing
        self.loaded = 0
        self._prob = osqp.OSQP()
        self._prob.setup(P, self.q, A, self.l, self.u, **settings)
        self._ext = getattr(self._prob, "_solver", None)
        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self._x0, self._y0 = np.zeros(A.shape[1]), np.zeros(A.shape[0])

    def solve(self) -> tuple[np.ndarray, str]:
        """Update the data, solve warm-started; (x, "solved" or OSQP's status in snake case)."""
        ext = self._ext
        if ext is None:  # pragma: no cover - other osqp wrappers
            self._prob.update(q=self.q, l=self.l, u=self.u, Ax=self.ax)
            res = self._prob.solve(raise_error=False)
            return np.array(res.x), _status_name(res.info.status)
        ext.update_data_vec(q=self.q, l=self.l, u=self.u)
        ext.update_data_mat(P_x=None, P_i=None, A_x=self.ax, A_i=None)
        ext.solve()
        if ext.info.status_val != self._solved:
            # a warm start from a very different problem can stall ADMM: retry once cold
            ext.warm_start(self._x0, self._y0)
            ext.solve()
        info = ext.info
        x = ext.solution.x
        if info.status_val == self._solved:
            return x, "solved"
        return x, _status_name(info.status)


def _status_name(status: str) -> str:
    """OSQP's status text, lower case with underscores ("solved", "primal_infeasible", ...)."""
    return str(status).strip().lower().replace(" ", "_")
