"""How closely a drawn vertical rate's intruder meets its drawn CPA height.

``python3 -m benchmarks.study_vertical_lag [--draws N] [--seed S] [--model suas]``

Flies N draws of the model (truth perception, nominal policy, embedded ownship) and reads,
from each trajectory log, the intruder's height at the nominal CPA time minus the drawn CPA
height (ownship altitude + vertical miss). The cards command an altitude ramp at the drawn
rate that starts rate x L nearer the CPA height (L: the platform's climb lag,
``encounter_model.CLIMB_LAG_S``); the airframe trails the command by its true lag L', so the
error is about rate x (L - L'). Prints per platform the median and largest |error| (m) and the
measured lag L' = L - error / rate (s, over draws with |rate| > 0.3 m/s), the figure
``CLIMB_LAG_S`` holds. Nothing is fitted.
"""

from __future__ import annotations

import argparse

import numpy as np

from encounters.campaign import importance as imp
from encounters.campaign.encounter_model import CLIMB_LAG_S, load_model
from encounters.core.cards import card_from_mapping
from encounters.core.loop import run_encounter


def main(argv: list[str] | None = None) -> int:
    """Run the study and print one line per platform."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--model", default="suas")
    args = ap.parse_args(argv)
    model = load_model(args.model, ["perception.mode=truth"])
    rows: list[tuple[str, float, float]] = []  # (platform, rate m/s, height error m)
    for s in imp.draw_samples(model, args.draws, seed=args.seed):
        card = card_from_mapping(model.card_mapping(s.draw, s.card_id, s.seed), "<study>")
        run = run_encounter(card, policy="nominal")
        log, cols = run.log.as_array(), run.log.columns
        t, h = log[:, cols.index("t_s")], -log[:, cols.index("int_d")]
        i = int(np.argmin(abs(t - float(s.draw["intruder.time_to_cpa_s"]))))
        h_cpa = float(s.draw["ownship.altitude_m"]) + float(s.draw["vertical_miss_m"])
        rows.append((str(s.draw["intruder.platform"]), float(s.draw["vertical_rate_mps"]), h[i] - h_cpa))
    for platform in sorted({p for p, _, _ in rows}):
        errs = [(r, e) for p, r, e in rows if p == platform]
        lags = [CLIMB_LAG_S.get(platform, 0.0) - e / r for r, e in errs if abs(r) > 0.3]
        line = (f"{platform}: {len(errs)} draws, |CPA height error| median "
                f"{np.median([abs(e) for _, e in errs]):.3f} m, max {max(abs(e) for _, e in errs):.3f} m")
        if lags:
            line += (f"; lag median {np.median(lags):.2f} s [{min(lags):.2f}, {max(lags):.2f}] "
                     f"(the cards lead by {CLIMB_LAG_S.get(platform, 0.0):g} s)")
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
