"""Predict a proposal's runs saved from pilot runs, before flying it.

``python3 -m benchmarks.study_proposal MODEL [--proposal NAME] PILOT_DIR [PILOT_DIR ...]``

A pilot directory is a ``visafe-sim sample ... --run`` directory (``samples.csv`` and
``runs/``), drawn from the model or from any proposal of the *same target* (checked: every
pilot draw's target log density recomputed from MODEL must equal the one recorded). For each
policy and event, with pilot weights w0 = p / q0 and the candidate proposal q of MODEL (its
default proposal, or its named proposal NAME):

- P = mean(w0 I): the pilot's estimate of the probability under the target;
- M = mean(w0 I p / q): the pilot's estimate of E_q[(w I)^2] = E_p[I p / q], the second
  moment of one weighted run drawn from q (both unbiased for any pilot proposal q0);
- predicted runs saved for the same standard error: P (1 - P) / (M - P^2);
- predicted ESS per run: 1 / E_p[p / q], estimated as mean(w0 p / q) over all pilot runs.

Several pilot directories are pooled by their run counts. A prediction rests on the pilot's
few failures (their count is printed); the proposal is then validated on fresh draws against
plain Monte Carlo (``benchmarks.study_importance``). Nothing is flown here.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

EVENTS = ("nmac", "loss_of_separation")


def pilot_rows(model, pilot: Path) -> list[tuple[float, float, dict[str, bool]]]:
    """(w0, p / q, {policy.event: happened}) per judged pilot run; refuses another target."""
    from encounters.campaign.store import ResultStore

    results: dict[str, dict[str, object]] = {}
    with ResultStore.in_dir(pilot / "runs") as store:
        for rec in store.records():
            if rec.status == "ok" and rec.result is not None:
                results.setdefault(rec.key.scenario, {})[rec.key.policy] = rec.result
    out = []
    with (pilot / "samples.csv").open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            draw = {v.name: row[v.name] if v.categorical else float(row[v.name])
                    for v in model.variables}
            lp = model.log_density(draw)
            if not math.isclose(lp, float(row["log_target"]), rel_tol=1e-9, abs_tol=1e-9):
                raise SystemExit(f"{pilot}: draw {row['card_id']} has target log density "
                                 f"{row['log_target']}, {lp!r} under {model.source}: another target")
            res = results.get(row["card_id"], {})
            events = {f"{pol}.{ev}": bool(getattr(r, ev)) for pol, r in res.items() for ev in EVENTS}
            lq = model.log_density(draw, proposal=True)
            out.append((float(row["weight"]), math.exp(lp - lq), events))
    return out


def main() -> None:
    """Print the prediction table."""
    from encounters.campaign.encounter_model import load_model

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model")
    p.add_argument("pilots", nargs="+", type=Path)
    p.add_argument("--proposal", default="default", help="a named proposal of MODEL")
    args = p.parse_args()
    model = load_model(args.model).with_proposal(args.proposal)
    pilots = [pilot_rows(model, d) for d in args.pilots]
    n_all = sum(len(r) for r in pilots)
    inv_ess = sum(sum(w0 * r for w0, r, _ in rows) for rows in pilots) / n_all
    print(f"proposal {args.proposal} of {model.source}; pilots: "
          + ", ".join(f"{d} ({len(r)} draws)" for d, r in zip(args.pilots, pilots, strict=True))
          + f"; predicted ESS {1.0 / inv_ess:.3f} per run\n")
    print("| policy | event | pilot failures | pilot P | predicted runs saved |")
    print("|---|---|---|---|---|")
    for policy in ("nominal", "visafe"):
        for event in EVENTS:
            key = f"{policy}.{event}"
            total_p = total_m = 0.0
            n = fails = 0
            for rows in pilots:
                judged = [(w0, r, e[key]) for w0, r, e in rows if key in e]
                n += len(judged)
                fails += sum(1 for *_, hit in judged if hit)
                total_p += sum(w0 for w0, _, hit in judged if hit)
                total_m += sum(w0 * r for w0, r, hit in judged if hit)
            if not n:
                continue
            prob, m2 = total_p / n, total_m / n
            var = m2 - prob * prob
            saved = prob * (1 - prob) / var if var > 0 else math.inf
            print(f"| {policy} | {event} | {fails} | {prob:.4f} | {saved:.1f}x |")


if __name__ == "__main__":
    main()
