"""``visafe-sim rehearse``: rehearse a field card across its tolerances (GO / NO-GO)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from encounters.cli.options import add_engine_options
from encounters.flighttest.rehearsal import rehearse, resolve_field_card


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim rehearse``."""
    p = subparsers.add_parser("rehearse", help="rehearse a flight-test field card (go/no-go)",
                              description="Fly a field card N times across its tolerances; "
                                          "print go/no-go, the reaction-time profile; write "
                                          "the report. Shipped field cards: E1 ... E5. Exit "
                                          "codes: 0 GO; 1 NO-GO (a criterion failed, or the "
                                          "reaction time is too short); 3 INCONCLUSIVE (no "
                                          "criterion failed, but the runs flown cannot show "
                                          "one either way, e.g. too few runs for the 95 % "
                                          "Clopper-Pearson bound of P(NMAC); the output says "
                                          "how many would decide it); 2 bad input (not a field "
                                          "card: it needs [expect] criteria and [randomise] "
                                          "tolerances), found before anything flies.")
    p.add_argument("card", metavar="FIELD_CARD", help="a field card file or a shipped one (E1)")
    p.add_argument("--runs", type=int, help="runs per policy (default: the card's)")
    p.add_argument("--seed", type=int, help="seed (default: the card's)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", type=Path, help="batch directory (default out/rehearse-<card>)")
    p.add_argument("--resume", action="store_true", help="continue the rehearsal in --out")
    add_engine_options(p)
    return p


def cmd_rehearse(args: argparse.Namespace) -> int:
    """``visafe-sim rehearse``: 0 = GO, 1 = NO-GO, 3 = INCONCLUSIVE."""
    out = args.out or Path("out") / f"rehearse-{Path(resolve_field_card(args.card)).stem}"
    r = rehearse(args.card, out, runs=args.runs, seed=args.seed,
                 overrides=tuple(args.overrides), perception=args.perception,
                 workers=args.workers, engine=args.engine, ray_address=args.ray_address,
                 run_fn=args.run_function, resume=args.resume, progress=not args.no_progress)
    print(r.text)
    if r.report:
        print(f"wrote {r.report}")
    return r.verdict.exit_code
