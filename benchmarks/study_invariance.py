"""Closed-loop invariance study of the safety filter's barriers: ``paper`` against ``backup``.

``python3 -m benchmarks.study_invariance [--encounters N] [--seed S] [--out FILE.json]
[--variants paper,backup] [--backup-set KEY=VALUE ...]``

Random encounters flown by the real loop (JSBSim intruder, the embedded ArduCopter-like
ownship, truth perception, the filter at 50 Hz), the same encounters for both variants:
intruder speed uniform on [1, 30] m/s (the multirotor up to 18 m/s, the VTOL above: the
project's airframes fly no faster), geometry head-on / overtake / crossing (angle uniform on
[10, 170] deg) with equal odds, nominal miss distance uniform on [0, 25] m on a random side,
time to the nominal CPA uniform on [20, 35] s, d_thr = 30 m. Per variant it prints: runs that
went infeasible (a relaxed step), runs infeasible while h <= 0 (a relaxed step whose h said
safe), runs that lost separation (and of those, the ones with no infeasible step), and the
closest approach in d_thr units. ``--backup-set`` adds card overrides to the backup variant's
runs only (e.g. ``cbf.margin_m=3``, ``cbf.horizon_s=120``: BARRIERS.md section 5).

Could any input have avoided the loss? For the first infeasible step of every such run, the
truth state at that step (ownship speed and course from its velocity, the intruder's
velocity held) is flown open loop through a set of input programs inside the actuation box in
the filter's own model (unicycle, box at the current speed every 0.05 s step, constant-velocity
intruder) for 60 s: constant inputs on a 9 x 21 grid of (v_dot, chi_dot), and every turn at
the full course rate to one of 72 courses (5 deg apart) then straight, at the least, zero or
largest speed rate. A run is "avoidable" when one of them keeps the range >= d_thr; the best
least range reached is reported too. This is a sampled check, not an exhaustive proof: it can
show that a loss was avoidable, and its failure to find an escape is evidence (not proof)
that none exists in the model.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time

import numpy as np

from encounters.core.cards import load_card
from encounters.core.loop import actuation_limits, run_encounter
from visafe.control import ActuationLimits

VARIANTS = ("paper", "backup")
GEOMETRIES = ("head-on", "overtake", "crossing")


def draw_encounters(n: int, seed: int) -> list[dict]:
    """n random encounter settings (card overrides), reproducible from seed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        speed = float(rng.uniform(1.0, 30.0))
        out.append({
            "intruder.platform": "multirotor" if speed <= 18.0 else "vtol",
            "intruder.speed_mps": speed,
            "intruder.geometry": GEOMETRIES[int(rng.integers(3))],
            "intruder.crossing_angle_deg": float(rng.uniform(10.0, 170.0)),
            "intruder.miss_distance_m": float(rng.uniform(0.0, 25.0)),
            "intruder.miss_side": ("left", "right")[int(rng.integers(2))],
            "intruder.time_to_cpa_s": float(rng.uniform(20.0, 35.0)),
        })
    return out


def _card(settings: dict, variant: str, extra: tuple[str, ...] = ()):
    """E1-above with the encounter's settings, truth perception, nothing randomised."""
    over = [f"{k}={json.dumps(v)}" for k, v in settings.items()]
    card = load_card("E1-above", [*over, f"cbf.variant={json.dumps(variant)}",
                                  "perception.mode=\"truth\"", *extra])
    return dataclasses.replace(card, randomise=())


def escape_search(state: np.ndarray, limits: ActuationLimits, dt: float = 0.05,
                  t_end: float = 60.0) -> float:
    """Largest least range (m) over the sampled input programs from state (see the module).

    state: (8,) own_n, own_e, own_vn, own_ve, int_n, int_e, int_vn, int_ve (m, m/s).
    """
    own = state[0:2]
    v0 = float(np.hypot(state[2], state[3]))
    chi0 = math.atan2(state[3], state[2])
    p_int, v_int = state[4:6], state[6:8]
    programs = []  # (v_dot fraction in [-1, 1] of the box, chi_dot or target course, kind)
    for a in np.linspace(-1.0, 1.0, 9):
        for c in np.linspace(-1.0, 1.0, 21):
            programs.append(("const", a, c))
    for a in (-1.0, 0.0, 1.0):
        for course in np.radians(np.arange(0.0, 360.0, 5.0)):
            programs.append(("turn", a, float(course)))
    n = len(programs)
    kind_turn = np.array([p[0] == "turn" for p in programs])
    a_frac = np.array([p[1] for p in programs])
    c_arg = np.array([p[2] for p in programs])
    p = np.tile(own, (n, 1)).astype(float)
    v = np.full(n, v0)
    chi = np.full(n, chi0)
    q = np.tile(p_int, (n, 1)).astype(float)
    best = np.full(n, np.hypot(*(p_int - own)))
    for _ in range(int(t_end / dt)):
        lo = np.maximum(limits.v_dot_min_mps2, (limits.v_min_mps - v) / limits.tau_v_s)
        hi = np.minimum(limits.v_dot_max_mps2, (limits.v_max_mps - v) / limits.tau_v_s)
        lo, hi = np.minimum(lo, limits.v_dot_max_mps2), np.maximum(hi, limits.v_dot_min_mps2)
        w = np.minimum(limits.chi_dot_max_rad_s, limits.a_lat_max_mps2 / np.maximum(v, 1e-6))
        vd = np.where(a_frac >= 0.0, a_frac * hi, -a_frac * lo)
        vd = np.clip(vd, lo, hi)
        turn_left = np.remainder(c_arg - chi + math.pi, 2 * math.pi) - math.pi
        cd = np.where(kind_turn, np.clip(turn_left / dt, -w, w), c_arg * w)
        chi_m, v_m = chi + 0.5 * cd * dt, v + 0.5 * vd * dt
        p = p + (v_m * dt)[:, None] * np.stack([np.cos(chi_m), np.sin(chi_m)], axis=1)
        v, chi = v + vd * dt, chi + cd * dt
        q = q + v_int * dt
        best = np.minimum(best, np.hypot(*(q - p).T))
    return float(best.max())


def study(n: int, seed: int, variants: tuple[str, ...] = VARIANTS,
          backup_set: tuple[str, ...] = ()) -> dict:
    encounters = draw_encounters(n, seed)
    runs = {v: [] for v in variants}
    t0 = time.perf_counter()
    for i, settings in enumerate(encounters):
        for variant in variants:
            card = _card(settings, variant, backup_set if variant == "backup" else ())
            run = run_encounter(card, "visafe", run_index=0)
            log = run.log
            cols = {name: log.column(name) for name in (
                "cbf_h", "cbf_slack", "own_n", "own_e", "own_vn", "own_ve",
                "int_n", "int_e", "int_vn", "int_ve", "est_valid")}
            relaxed = cols["cbf_slack"] > 0.0
            safe_h = cols["cbf_h"] <= 0.0
            d_thr = run.result.d_thr_m
            rec = {
                "encounter": i, **settings,
                "separation_min_m": run.result.separation_min_m,
                "separation_d_thr": run.result.separation_min_m / d_thr,
                "loss": bool(run.result.loss_of_separation),
                "infeasible_steps": int(run.result.qp_infeasible_steps),
                "infeasible_h_le_0_steps": int(np.sum(relaxed & safe_h)),
                "outcome": run.result.outcome.value,
            }
            if rec["infeasible_steps"]:
                k = int(np.argmax(relaxed))
                state = np.array([cols[c][k] for c in ("own_n", "own_e", "own_vn", "own_ve",
                                                       "int_n", "int_e", "int_vn", "int_ve")])
                best = escape_search(state, actuation_limits(card))
                rec.update(first_infeasible_h=float(cols["cbf_h"][k]),
                           first_infeasible_range_m=float(np.hypot(state[4] - state[0],
                                                                   state[5] - state[1])),
                           escape_best_min_range_m=best, escape_avoidable=best >= d_thr)
            runs[variant].append(rec)
        print(f"encounter {i + 1}/{n} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return {"encounters": n, "seed": seed, "backup_set": list(backup_set), "runs": runs}


def summarise(doc: dict) -> list[str]:
    lines = ["| variant | runs | infeasible runs | infeasible while h <= 0 | losses (< d_thr) | "
             "losses with no infeasible step | closest approach / d_thr (min, median) | "
             "infeasible starts avoidable (sampled) |", "|---|---:|---:|---:|---:|---:|---|---|"]
    for variant, recs in doc["runs"].items():
        infeasible = [r for r in recs if r["infeasible_steps"]]
        inf_safe = [r for r in recs if r["infeasible_h_le_0_steps"]]
        losses = [r for r in recs if r["loss"]]
        loss_feasible = [r for r in losses if not r["infeasible_steps"]]
        ratios = [r["separation_d_thr"] for r in recs]
        avoidable = [r for r in infeasible if r["escape_avoidable"]]
        lines.append(
            f"| {variant} | {len(recs)} | {len(infeasible)} | {len(inf_safe)} | {len(losses)} | "
            f"{len(loss_feasible)} | {min(ratios):.2f}, {statistics.median(ratios):.2f} | "
            f"{len(avoidable)} of {len(infeasible)} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks.study_invariance")
    parser.add_argument("--encounters", type=int, default=100)
    parser.add_argument("--seed", type=int, default=15)
    parser.add_argument("--out", default=None, help="write every run's record as JSON here")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help="comma-separated, of: " + ", ".join(VARIANTS))
    parser.add_argument("--backup-set", action="append", default=[], metavar="KEY=VALUE",
                        help="card override for the backup variant's runs (repeatable)")
    args = parser.parse_args(argv)
    variants = tuple(v for v in args.variants.split(",") if v)
    if not variants or any(v not in VARIANTS for v in variants):
        parser.error(f"--variants {args.variants!r}: allowed a comma-separated subset of "
                     f"{', '.join(VARIANTS)}")
    doc = study(args.encounters, args.seed, variants, tuple(args.backup_set))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(doc, f, indent=1)
    print("\n".join(summarise(doc)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
