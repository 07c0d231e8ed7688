"""``visafe-sim sample``: draw encounters of a model as cards (and fly them, weighted)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from encounters.cli.options import add_engine_options, command_line
from encounters.core.errors import VisafeSimError


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``visafe-sim sample``."""
    p = subparsers.add_parser(
        "sample", help="draw encounters of an encounter model as cards (optionally fly them)",
        description="Draw N encounters of MODEL (a shipped model: suas, crewed_fixed_wing; a "
                    "model TOML file; or an MIT LL Bayesian-network parameter file, see "
                    "--mitll-*) and write them as cards into OUT/cards with OUT/samples.csv. "
                    "--proposal draws from the model's importance-sampling proposal and "
                    "weights each draw; --run flies the cards through the batch engine into "
                    "OUT/runs and prints the weighted P(NMAC), P(loss of separation), risk "
                    "ratio and effective sample size.")
    p.add_argument("model", metavar="MODEL", help="shipped model name or a model file")
    p.add_argument("--n", type=int, required=True, help="number of encounters to draw")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--proposal", nargs="?", const="default", default=None, metavar="NAME",
                   help="draw from the model's proposal (or its named proposal NAME, one per "
                        "event: see the model's [proposals.NAME]) and weight by target/proposal")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a card value of every draw; on a drawn variable it holds that "
                        "variable fixed (the estimates are then conditional on it)")
    p.add_argument("--run", action="store_true", help="fly the cards and print the estimates")
    p.add_argument("--policies", default="nominal,visafe", help="with --run (default both)")
    p.add_argument("--mitll-pairing", default="crewed_fixed_wing", metavar="MODEL",
                   help="for an MIT LL file: the model whose ownship, miss distances and "
                        "weather pair with the drawn intruder (default crewed_fixed_wing)")
    p.add_argument("--mitll-platform", default="c172",
                   help="for an MIT LL file: the intruder platform of the cards (default c172)")
    add_engine_options(p, workers_default=1)
    return p


MAX_SAMPLES = 1_000_000


def cmd_sample(args: argparse.Namespace) -> int:
    """Draw, write, optionally fly and estimate."""
    import numpy as np

    from encounters.campaign import importance as imp
    from encounters.campaign.encounter_model import load_model
    from encounters.core.seeding import check_seed

    if isinstance(args.n, bool) or not 1 <= args.n <= MAX_SAMPLES:
        raise VisafeSimError(f"--n {args.n}: allowed 1 .. {MAX_SAMPLES}")
    check_seed(args.seed)
    from encounters.core.output_paths import check_output_dir

    check_output_dir(args.out)
    from encounters.campaign import mitll

    if mitll.is_mitll_file(args.model):
        model = mitll.load_paired_model(args.model, args.mitll_pairing, args.mitll_platform,
                                        args.overrides)
        if args.proposal:  # the network stays the target; the pairing's proposal weights it
            import dataclasses

            model = dataclasses.replace(model, pairing=model.pairing.with_proposal(args.proposal))
    else:
        model = load_model(args.model, args.overrides)
        if args.proposal:
            model = model.with_proposal(args.proposal)
    # the default proposal is recorded as before (true), a named one by its name
    proposal_arg: bool | str = True if args.proposal == "default" else (args.proposal or False)
    meta = {"command": command_line(),
            "args": {"model": str(args.model), "n": args.n, "seed": args.seed,
                     "proposal": proposal_arg, "overrides": list(args.overrides),
                     "mitll_pairing": args.mitll_pairing, "mitll_platform": args.mitll_platform},
            "model": {"name": model.name, "source": model.source, "description": model.description,
                      "sources": list(model.sources), "nmac": model.nmac,
                      "fixed": dict(model.fixed)}}
    samples = model.draw_samples(args.n, args.seed, proposal=bool(args.proposal)) \
        if hasattr(model, "draw_samples") else \
        imp.draw_samples(model, args.n, args.seed, proposal=bool(args.proposal))
    paths, unvalidated = imp.write_samples(model, samples, args.out, meta)
    w = [s.weight for s in samples]
    how = "drawn from the model" if not args.proposal else "proposal, weighted" \
        if proposal_arg is True else f"proposal {args.proposal}, weighted"
    print(f"sample: {len(paths)} cards of model {model.name} in {args.out / imp.CARDS_DIR} "
          f"({how}); "
          f"ESS of the weights {imp.ess(np.array(w)):.1f}; "
          f"draws and weights in {args.out / imp.SAMPLES_FILE}")
    tries = [s.tries for s in samples if hasattr(s, "tries")]
    if tries:
        print(f"note: {sum(tries)} draws of the network for {len(tries)} encounters the cards can "
              f"fly (acceptance {len(tries) / sum(tries):.1%}): the cards are conditioned on the "
              "platform's speed envelope and the pairing's ownship altitudes")
    if mitll.is_mitll_file(args.model) and "rotorcraft" in Path(args.model).name.lower():
        # MIT LL names the aircraft class only in the file name (uncor_1200only_rotorcraft_...)
        print(f"note: the rotorcraft tracks are flown by the {args.mitll_platform!r} card "
              "platform (no crewed rotorcraft airframe exists): hover and slow flight are not "
              "represented, and draws outside its speed envelope are rejected")
    for name, value in model.fixed:
        print(f"note: {name} held at {value!r}: the draws are conditional on it")
    if unvalidated:
        print(f"note: {unvalidated} card(s) name an intruder platform this build does not "
              "register; they were written but not validated, and fly once it exists")
    if not args.run:
        return 0
    if unvalidated:
        raise VisafeSimError(f"--run: {unvalidated} card(s) name an intruder platform this "
                             "build does not register; they cannot fly")
    from encounters.campaign.batch import BatchSpec, parse_policies, run_batch
    from encounters.campaign.store import ResultStore

    spec = BatchSpec(cards=tuple(str(p) for p in paths), runs=1,
                     policies=parse_policies(args.policies), keep_logs=0)
    runs_dir = args.out / imp.RUNS_DIR
    try:
        summary = run_batch(spec, runs_dir, workers=args.workers, engine=args.engine,
                            ray_address=args.ray_address, resume=True,
                            run_fn=args.run_function, progress=not args.no_progress,
                            echo=lambda _text: None)
    except KeyboardInterrupt:
        sys.stderr.write(f"visafe-sim: interrupted; finished runs are kept in {runs_dir}; run "
                         "the same command again to continue\n")
        return 130
    print(f"runs: {summary.ran} flown in {summary.wall_time_s:.1f} s, {summary.already_done} "
          f"already done, {summary.errors} errors; store {runs_dir / 'results.sqlite'}")
    with ResultStore.in_dir(runs_dir) as store:
        est = imp.estimate(samples, store.records())
    print(imp.format_estimates(est))
    out = args.out / imp.ESTIMATES_FILE
    out.write_text(json.dumps({**meta, "estimates": est.to_dict()}, indent=2) + "\n",
                   encoding="utf-8")
    print(f"estimates: {out}")
    from encounters.campaign.search_report import write_sample_report

    print(f"report: {write_sample_report(args.out, samples, est, meta)}")
    return 0
