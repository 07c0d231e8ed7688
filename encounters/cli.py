"""``visafe-sim``: the one console script, with subcommands.

Configuration merges the defaults, then the card, then ``--set key=value`` overrides (values
parsed as TOML literals; a bare word is taken as a string). Every user error prints one line
``visafe-sim: error: ...`` and exits with code 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from aircraft.base import AircraftError
from encounters import batch, checks, rehearsal, render_job, report
from encounters.autopilots import AUTOPILOTS
from encounters.errors import VisafeSimError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"visafe-sim: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def _add_card_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("card", metavar="CARD_OR_ID", help="a card file (.toml) or a built-in id, e.g. E1")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a card value, e.g. --set cbf.d_thr_m=40 (repeatable)")
    p.add_argument("--perception", choices=("truth", "surrogate", "rendered"),
                   help="perception mode (overrides the card's perception.mode)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="visafe-sim", description="ViSafe mid-air encounter simulator")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("cards", help="list the built-in encounter cards")

    run = sub.add_parser("run", help="fly one encounter and write its outputs")
    _add_card_options(run)
    run.add_argument("--seed", type=int, help="card seed (default: the card's)")
    run.add_argument("--run-index", type=int, default=0, help="run index within the seed (spawn key)")
    run.add_argument("--policy", choices=("nominal", "visafe"), default="visafe")
    run.add_argument("--out", type=Path, help="output directory (default: out/<card>-<policy>-s<seed>)")
    run.add_argument("--autopilot", choices=AUTOPILOTS, default="embedded",
                     help="embedded model (default), ArduPilot SITL through DroneKit, or "
                          "ardupilot-lockstep (SITL flying the JSBSim X6 on the loop's clock)")
    run.add_argument("--sitl-bin", type=Path, help="ArduCopter SITL binary (default: $VISAFE_ARDUCOPTER)")
    run.add_argument("--sitl-params", type=Path,
                     help="folder with copter.parm and copter-hexa.parm "
                          "(default: beside the binary's source tree)")
    run.add_argument("--speedup", type=float, default=10.0, help="SITL --speedup (default 10)")
    run.add_argument("--instance", type=int, default=0, help="SITL instance; ports move by 10 per instance")
    for module in (render_job, batch, report, rehearsal, checks, _detector_training):
        module.add_parser(sub)
    return parser


def _overrides(args: argparse.Namespace) -> list[str]:
    from encounters.cards import perception_override

    return perception_override(list(args.overrides), getattr(args, "perception", None))


def cmd_cards(args: argparse.Namespace) -> int:
    """List the built-in cards."""
    from encounters.cards import builtin_card_ids, load_card

    print(f"{'id':<10} {'intruder':<11} {'geometry':<9} {'horizon':<7} {'runs':>5}  title")
    for card_id in builtin_card_ids():
        card = load_card(card_id)
        i = card.intruder
        print(f"{card.id:<10} {i.platform + ' ' + format(i.speed_mps, 'g'):<11} {i.geometry:<9} "
              f"{i.horizon:<7} {card.runs:>5}  {card.title}")
    return 0


def check_run_args(args: argparse.Namespace) -> None:
    """Refuse ``run``'s numeric options outside what they mean, before any card is loaded.

    ``--seed`` and ``--run-index``: integers 0 .. 2**63 - 1; ``--speedup``: a finite number
    above 0 (whatever the autopilot; the embedded one does not use it); ``--instance``: 0-50.
    """
    from encounters.seeding import check_run_index, check_seed

    if args.seed is not None:
        check_seed(args.seed)
    check_run_index(args.run_index)
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        raise VisafeSimError(f"--speedup {args.speedup}: allowed a finite number above 0")
    if not 0 <= args.instance <= 50:
        raise VisafeSimError(f"--instance {args.instance}: allowed 0-50")


def cmd_run(args: argparse.Namespace) -> int:
    """Fly one encounter, print a summary, write the outputs."""
    from encounters.autopilots import ownship_factory
    from encounters.cards import load_card
    from encounters.outputs import check_output_dir, write_run_outputs
    from encounters.simulation import run_encounter

    check_run_args(args)
    card = load_card(args.card, _overrides(args))
    seed = card.seed if args.seed is None else args.seed
    out = args.out or Path("out") / f"{card.id}-{args.policy}-s{seed}-r{args.run_index}"
    check_output_dir(out)
    factory = ownship_factory(args.autopilot, args.sitl_bin, args.sitl_params, args.speedup,
                              args.instance)
    run = run_encounter(card, policy=args.policy, run_index=args.run_index, seed=seed,
                        ownship_factory=factory)
    written = write_run_outputs(run, out)
    r = run.result
    hroc = "n/a" if r.hroc_mps is None else f"{r.hroc_mps:.2f} m/s"
    print(f"card       {r.card_id} (run {r.run_index}, seed {r.seed})  policy {r.policy}  "
          f"perception {r.perception}")
    print(f"autopilot  {r.autopilot}")
    print(f"geometry   {run.card.intruder.geometry}, intruder {run.card.intruder.platform} "
          f"{run.card.intruder.speed_mps:g} m/s {run.card.intruder.horizon} the horizon, "
          f"nominal miss {r.miss_distance_nominal_m:.1f} m at t={r.t_cpa_nominal_s:.1f} s")
    print(f"outcome    {r.outcome.value}")
    if r.message:  # a fault's (or an error's) own words: why the run ended where it did
        print(f"fault      {r.message}")
    if math.isfinite(r.separation_min_m):
        print(f"separation {r.separation_min_m:.2f} m at t={r.t_cpa_s:.2f} s "
              f"(d_thr {r.d_thr_m:g} m, vertical {r.vertical_separation_at_cpa_m:.1f} m)")
    else:
        print(f"separation n/a (no sample: the run ended before it started; d_thr {r.d_thr_m:g} m)")
    print(f"NMAC       {'yes' if r.nmac else 'no'}   HROC {hroc}   "
          f"CBF active {100 * r.cbf_active_fraction:.0f} % of control steps")
    if r.fail_safe_steps:
        print(f"fail-safe  {r.fail_safe_steps} control steps braked and held on numbers the "
              f"safety filter could not trust (the log's cbf_fail_safe column)")
    planned_s = run.initial.duration_s
    cut_short = r.duration_s < planned_s - 0.05  # the planned end is rounded to a physics tick
    of_planned = f" (of {planned_s:.1f} s planned)" if cut_short else ""
    rate = r.duration_s / run.wall_time_s if run.wall_time_s > 0 else 0.0
    print(f"time       {r.duration_s:.1f} s simulated{of_planned} in {run.wall_time_s:.2f} s "
          f"({rate:.0f}x real time)")
    for path in written.values():
        print(f"wrote      {path}")
    return 0


COMMANDS = {"cards": cmd_cards, "run": cmd_run, "render": render_job.cmd_render,
            "batch": batch.cmd_batch,
            "report": report.cmd_report, "rehearse": rehearsal.cmd_rehearse,
            "check": checks.cmd_check}

# Detector training and evaluation (issue 6); the module loads torch and VTK only when run.
from encounters import detector_training as _detector_training  # noqa: E402

COMMANDS.update({"train-detector": _detector_training.cmd_train_detector,
                 "eval-detector": _detector_training.cmd_eval_detector})


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``visafe-sim`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (VisafeSimError, AircraftError) as exc:
        sys.stderr.write(f"visafe-sim: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("visafe-sim: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
