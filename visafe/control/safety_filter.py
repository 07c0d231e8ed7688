"""The CBF-QP safety filter on OSQP (DESIGN.md section 5, issue 4).

    min_u ||u - u_nom||^2   s.t.  row_i . u >= bound_i (one CBF row per intruder),
                                  u_min(v) <= u <= u_max(v) (the actuation box)

How it is solved, every control tick:

1. No confirmed estimate: u_safe = u_nom, no solve (status "no_intruder").
2. u_c = clip(u_nom, box). If u_c satisfies every CBF row it is the QP's exact solution
   (the projection onto the box is the unconstrained-by-rows minimiser): u_safe = u_c, no
   solve (status "inactive", active False). With the nominal controller's own clipping
   u_c = u_nom, so u_safe = u_nom whenever the filter is inactive.
3. Feasibility of {box} intersected with the rows is decided exactly (one row: the row's
   maximum over the box, closed form; several rows: the 2-D polygon's candidate vertices).
   Feasible: the hard QP (2 variables, no slack) is solved (status "solved"), slack = 0.
   Infeasible: the relaxed QP with one slack per row, min ||u - u_nom||^2 + w sum s_i,
   row_i . u + s_i >= bound_i, s_i >= 0, is solved (status "relaxed", feasible False) and
   the slack reported is the remaining violation bound_i - row_i . u_safe (> 0). The slack's
   weight is linear (an exact penalty): with w above the rows' multipliers the relaxed
   solution is the least-violating input in the box, and of those the nearest to u_nom; a
   quadratic weight as heavy as that made OSQP's ADMM stall (20000 iterations at w = 1e4).
   So the slack is non-zero exactly when the condition cannot hold inside the box.
   OSQP is capped at 2000 iterations (about 1 ms); when it stops short it is retried once
   from a cold start (a warm start from a very different problem can stall ADMM), and should
   that stop short too (ADMM is slow in a thin wedge between two nearly opposite rows) the
   2-D problem is solved by enumeration instead and the status says so
   ("solved_fallback:..." / "relaxed_fallback:...").

Both QPs are set up once at construction with a fixed sparsity pattern (max_intruders rows;
unused rows have zero coefficients and bounds -inf) and are updated (q, A values, l, u) and
warm-started each call. The rows are normalised to unit length inside the QPs (the solution
does not change; the slack weight then acts on a violation measured in u's units).

An estimate older than the odometry is propagated to the odometry's time with the relative
velocity (at most ``max_extrapolation_s``); more confirmed intruders than ``max_intruders``
keep the ``max_intruders`` with the largest h (the most threatening).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from visafe.control.cbf import CBFParams, cbf_row_scalars
from visafe.control.errors import ControlError
from visafe.control.nominal import _SPEED_FOR_COURSE_MPS, ActuationLimits
from visafe.types import IntruderEstimate, Odometry

_INF = 1e30  # OSQP_INFTY
_FEAS_TOL = 1e-9  # feasibility tolerance on a normalised row, units of u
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
        h: (m,) barrier value per intruder (<= 0 safe), units of d^n.
        h_max: largest h (nan without intruders).
        cbf_row: (m, 2) row coefficients k a per intruder.
        cbf_bound: (m,) the rows' lower bounds lam h - n d^(n-1) d_dot - k b.
        margin: (m,) row . u_safe - bound (>= 0 where the condition holds).
        slack: (m,) violation bound - row . u_safe left by the relaxed QP; zeros when feasible.
        active: True when u_nom (clipped to the box) violated a CBF row, so u_safe was solved.
        feasible: False when the CBF condition cannot hold inside the box (relaxed solve).
        solve_time_s: wall time of the QP update(s) and solve(s), s (0 without a solve).
        status: "no_intruder", "inactive", "solved", "relaxed"; "solved_fallback:<osqp status>"
            / "relaxed_fallback:<osqp status>" when OSQP stopped short and the 2-D problem was
            solved by enumeration instead (see ``_fallback``).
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
    frozen); the unit tests check the field names match the dataclass's.
    """
    obj = object.__new__(CertifiedCommand)
    obj.__dict__.update(fields)
    return obj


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
    ) -> None:
        """Build both QPs.

        Args:
            params: barrier parameters (default CBFParams()).
            limits: actuation box (default ActuationLimits()).
            max_intruders: number of CBF rows (>= 1).
            slack_weight: linear weight w of sum s_i in the relaxed QP (normalised rows, > 0).
            eps: OSQP's eps_abs and eps_rel (solutions are also polished).
            max_extrapolation_s: longest propagation of an estimate to the odometry's time, s.
        """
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
    ) -> list[tuple[float, float, float, float, int]]:
        """(h, row0, row1, bound, track_id) per confirmed estimate, at the odometry's time."""
        vn, ve = odometry.v_ned[:2].tolist()
        t_odo = float(odometry.time_s)
        out = []
        for est in estimates:
            if not est.confirmed:
                continue
            vin, vie = est.v_int_ne[:2].tolist()
            d, th = float(est.d_m), float(est.theta_rad)
            dt = t_odo - float(est.time_s)
            if dt > 0.0:
                dt = min(dt, self.max_extrapolation_s)
                pn = d * math.cos(th) + (vin - vn) * dt
                pe = d * math.sin(th) + (vie - ve) * dt
                d, th = math.hypot(pn, pe), math.atan2(pe, pn)
            if not math.isfinite(d):
                raise ControlError(
                    f"SafetyFilter.certify: estimate {est.track_id} has non-finite d_m {est.d_m}"
                )
            h, _, _, r0, r1, bnd = cbf_row_scalars(
                max(d, 1e-3), th, v_own, chi_own, vin, vie, self.params
            )
            out.append((h, r0, r1, bnd, int(est.track_id)))
        if len(out) > self.max_intruders:
            out.sort(key=lambda r: -r[0])
            del out[self.max_intruders :]
        return out

    def certify(
        self, estimates: Sequence[IntruderEstimate], odometry: Odometry, u_nom: np.ndarray
    ) -> CertifiedCommand:
        """Certify u_nom (2,) = [v_dot m/s^2, chi_dot rad/s] against the confirmed estimates."""
        u_nom = np.array(u_nom, dtype=float)
        if u_nom.shape != (2,) or not (math.isfinite(u_nom[0]) and math.isfinite(u_nom[1])):
            raise ControlError(
                f"SafetyFilter.certify: u_nom must be finite, shape (2,), got {u_nom}"
            )
        vn, ve = odometry.v_ned[:2].tolist()
        v_own = math.hypot(vn, ve)
        if v_own < _SPEED_FOR_COURSE_MPS:
            chi_own = float(odometry.euler_rad[2])
        else:
            chi_own = math.atan2(ve, vn)
        rows = self._rows(estimates, odometry, v_own, chi_own)
        m = len(rows)
        if m == 0:
            return _certified(
                u_safe=u_nom.copy(),
                u_nom=u_nom,
                track_ids=(),
                h=_EMPTY,
                h_max=math.nan,
                cbf_row=_EMPTY_ROWS,
                cbf_bound=_EMPTY,
                margin=_EMPTY,
                slack=_EMPTY,
                active=False,
                feasible=True,
                solve_time_s=0.0,
                status="no_intruder",
            )
        lo, hi, w = self.limits.box_scalars(v_own)
        return self._filter(rows, u_nom, (lo, hi, -w, w))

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
        code. The result's h is nan and its track ids are 0..m-1.
        """
        rows = np.asarray(rows, dtype=float).reshape(-1, 2)
        bounds = np.asarray(bounds, dtype=float).reshape(-1)
        if not 1 <= rows.shape[0] <= self.max_intruders or bounds.shape != (rows.shape[0],):
            raise ControlError(
                f"SafetyFilter.solve_qp: need 1..{self.max_intruders} rows (m, 2) and bounds "
                f"(m,), got {rows.shape} and {bounds.shape}"
            )
        if not np.all(np.asarray(u_min) <= np.asarray(u_max)):
            raise ControlError(f"SafetyFilter.solve_qp: need u_min <= u_max, got {u_min}, {u_max}")
        lst = [
            (math.nan, float(r[0]), float(r[1]), float(b), i)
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
        """Run steps 2-3 of the module docstring for rows (h, row0, row1, bound, id)."""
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
        for _, r0, r1, bnd, _ in rows:
            nrm = max(math.hypot(r0, r1), 1e-12)
            rows_n.append((r0 / nrm, r1 / nrm, bnd / nrm))
        if len(rows_n) == 1:
            r0, r1, bnd = rows_n[0]
            best = max(r0 * lo0, r0 * hi0) + max(r1 * lo1, r1 * hi1)
            feasible = best >= bnd - _FEAS_TOL
        else:
            arr = np.array(rows_n)
            feasible = feasible_in_box(
                arr[:, :2], arr[:, 2], np.array([lo0, lo1]), np.array([hi0, hi1])
            )
        if feasible:
            x, status = self._solve(self._hard, rows_n, box, u0, u1)
            if status != "solved":  # ADMM too slow (a thin wedge of several rows): exact 2-D
                x = _fallback(rows_n, box, u0, u1, relaxed=False)
                if x is None:  # numerically borderline: relax instead
                    feasible = False
                else:
                    status = f"solved_fallback:{status}"
        if not feasible:
            x, status = self._solve(self._rel, rows_n, box, u0, u1)
            if status == "solved":
                status = "relaxed"
            else:
                x = _fallback(rows_n, box, u0, u1, relaxed=True)
                status = f"relaxed_fallback:{status}"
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
) -> np.ndarray | None:
    """Solve the 2-D problem by enumeration when OSQP stops short (max_iter); rare.

    Candidates: u_nom clipped, the box corners, u_nom's projection onto every constraint line
    (rows and box edges) and every pairwise intersection of those lines, all in the box. Hard
    (relaxed False): the nearest feasible candidate, which is exact (a strictly convex QP's
    optimum is u_nom, a projection onto one line, or a vertex); None when none is feasible.
    Relaxed: the candidate with the least total violation, then the nearest (approximate).
    """
    lo0, hi0, lo1, hi1 = box
    normals = np.array([(r0, r1) for r0, r1, _ in rows_n] + [(1, 0), (-1, 0), (0, 1), (0, -1)])
    offsets = np.array([b for _, _, b in rows_n] + [lo0, -hi0, lo1, -hi1])
    u = np.array([u0, u1])
    lo, hi = np.array([lo0, lo1]), np.array([hi0, hi1])
    cands = [np.clip(u, lo, hi)]
    cands += [np.array(c) for c in ((lo0, lo1), (lo0, hi1), (hi0, lo1), (hi0, hi1))]
    cands += list(u + (offsets - normals @ u)[:, None] * normals)  # unit normals
    i, j = np.triu_indices(len(offsets), k=1)
    det = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    x = (offsets[i] * normals[j, 1] - offsets[j] * normals[i, 1]) / det
    y = (normals[i, 0] * offsets[j] - normals[j, 0] * offsets[i]) / det
    pts = np.vstack([np.array(cands), np.stack([x, y], axis=1)])
    pts = pts[np.all((pts >= lo - 1e-9) & (pts <= hi + 1e-9), axis=1)]
    pts = np.clip(pts, lo, hi)
    m = len(rows_n)
    margins = pts @ normals[:m].T - offsets[:m]
    dist = np.sum((pts - u) ** 2, axis=1)
    if not relaxed:
        feas = np.all(margins >= -10.0 * _FEAS_TOL, axis=1)
        if not np.any(feas):
            return None
        return pts[feas][np.argmin(dist[feas])]
    violation = np.sum(np.maximum(-margins, 0.0), axis=1)
    return pts[np.lexsort((dist, np.round(violation, 12)))[0]]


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
