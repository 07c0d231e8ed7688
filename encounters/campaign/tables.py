"""The paper's Table II from a batch's store, with 95 % confidence intervals, beside the paper.

Rows: one per scenario (card x weather), one per paper scenario (``E1`` = ``E1-above`` and
``E1-below`` over every weather, the paper's 4000-run rows) and, over the cards that exist
above and below the horizon (E1-E3), one per horizon (the paper's 6000-run rows). Columns per
policy: separation minimum mean +- std (m) with a t interval of the mean; P(NMAC) with an
exact Clopper-Pearson interval (scipy.stats.beta); the number of violations (runs that lost
separation, ``loss_of_separation``) with a Clopper-Pearson interval of its rate; HROC mean +-
std (m/s) with a t interval; and the risk ratio P(NMAC | ViSafe) / P(NMAC | nominal).

Risk ratio and its interval are computed on the *paired* runs only (the same scenario,
weather, run index and seed flown with both policies):

- when every paired nominal run is an NMAC (the paper's design, and the built-in cards'),
  the ratio is P(NMAC | ViSafe) exactly, and its interval is the Clopper-Pearson interval of
  the ViSafe NMAC count (method ``exact``);
- otherwise a paired bootstrap: the pairs are resampled with replacement
  (:data:`BOOTSTRAP_RESAMPLES` times, a fixed seed :data:`BOOTSTRAP_SEED`, so the interval is
  reproducible), drawn as multinomial counts of the four pair types (both NMAC, ViSafe only,
  nominal only, neither), and the 2.5/97.5 % percentiles of the resampled ratio are taken
  (method ``bootstrap``); resamples without a nominal NMAC are dropped;
- with no nominal NMAC at all the ratio is undefined (None).

Rows without paired data (a one-policy batch) have no risk ratio.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources

import numpy as np

from encounters.campaign.store import RunRecord

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 20250
PAPER_GROUPS = ("E1", "E2", "E3")
POLICY_ORDER = ("nominal", "visafe")


@dataclass(frozen=True)
class Interval:
    """A two-sided 95 % confidence interval [low, high] (units of its quantity)."""

    low: float
    high: float

    def text(self, fmt: str = ".3f") -> str:
        """``[low, high]``."""
        return f"[{self.low:{fmt}}, {self.high:{fmt}}]"


@dataclass(frozen=True)
class PolicyStats:
    """One policy's columns of one row (distances m, rates m/s; probabilities 0..1)."""

    policy: str
    runs: int
    sep_mean_m: float
    sep_std_m: float
    sep_ci_m: Interval
    nmac: int
    p_nmac: float
    p_nmac_ci: Interval
    violations: int
    violation_rate_ci: Interval
    hroc_runs: int
    hroc_mean_mps: float | None
    hroc_std_mps: float | None
    hroc_ci_mps: Interval | None


@dataclass(frozen=True)
class PaperRow:
    """The paper's figures for one row (Table II or III); None where the paper has none."""

    label: str
    sep_nominal_mean_m: float | None
    sep_nominal_std_m: float | None
    sep_visafe_mean_m: float | None
    sep_visafe_std_m: float | None
    p_nmac_nominal: float | None
    p_nmac_visafe: float | None
    risk_ratio_visafe: float | None
    violations_nominal: int | None
    violations_visafe: int | None


@dataclass(frozen=True)
class TableRow:
    """One row: its label and level, both policies' stats and the paired risk ratio.

    Attributes:
        label: e.g. ``E1-above/dusk``, ``E1``, ``above horizon (E1, E2, E3)``.
        level: "scenario" (card x weather), "group" (paper scenario) or "horizon".
        nominal, visafe: the policies' columns (None if the batch did not fly it).
        pairs: number of paired runs; pair_nmac: (both, visafe only, nominal only, neither).
        risk_ratio, risk_ratio_ci, risk_ratio_method: see the module docstring.
        paper: the paper's figures for the row, if it has them.
    """

    label: str
    level: str
    nominal: PolicyStats | None
    visafe: PolicyStats | None
    pairs: int
    pair_nmac: tuple[int, int, int, int]
    risk_ratio: float | None
    risk_ratio_ci: Interval | None
    risk_ratio_method: str
    paper: PaperRow | None

    def policy(self, name: str) -> PolicyStats | None:
        """Return the stats of policy ``name``."""
        return self.nominal if name == "nominal" else self.visafe


@dataclass(frozen=True)
class Tables:
    """All rows of a batch: per scenario, then the paper's rows (groups and horizons)."""

    scenarios: tuple[TableRow, ...]
    summary: tuple[TableRow, ...]


# ---------------------------------------------------------------------------------------------
# Intervals


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> Interval:
    """Exact binomial interval of k successes in n trials (scipy.stats.beta quantiles)."""
    from scipy.stats import beta

    if n <= 0:
        return Interval(math.nan, math.nan)
    alpha = 1.0 - confidence
    low = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return Interval(low, high)


def mean_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """Student-t interval of the mean of values (degenerate for n < 2)."""
    from scipy.stats import t

    n = values.size
    mean = float(np.mean(values)) if n else math.nan
    if n < 2:
        return Interval(mean, mean)
    half = float(t.ppf(0.5 + confidence / 2, n - 1) * np.std(values, ddof=1) / math.sqrt(n))
    return Interval(mean - half, mean + half)


def paired_risk_ratio(both: int, visafe_only: int, nominal_only: int, neither: int,
                      confidence: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> tuple[float | None, Interval | None, str]:
    """Risk ratio of paired binary outcomes and its interval (see the module docstring).

    Returns (ratio, interval, method) with method "exact", "bootstrap" or "undefined".
    """
    n = both + visafe_only + nominal_only + neither
    nominal_events = both + nominal_only
    visafe_events = both + visafe_only
    if n == 0 or nominal_events == 0:
        return None, None, "undefined"
    ratio = visafe_events / nominal_events
    if nominal_events == n:
        return ratio, clopper_pearson(visafe_events, n, confidence), "exact"
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(n, np.array([both, visafe_only, nominal_only, neither]) / n,
                             size=resamples)
    den = counts[:, 0] + counts[:, 2]
    keep = den > 0
    ratios = (counts[keep, 0] + counts[keep, 1]) / den[keep]
    alpha = 1.0 - confidence
    low, high = np.quantile(ratios, [alpha / 2, 1 - alpha / 2])
    return ratio, Interval(float(low), float(high)), "bootstrap"


# ---------------------------------------------------------------------------------------------
# Paper reference


def _num(text: str) -> float | None:
    text = text.strip()
    return float(text) if text else None


def paper_reference(table: str = "simulation") -> dict[str, PaperRow]:
    """Load the paper's Table II ("simulation") or III ("flight") by row label."""
    name = {"simulation": "table2_simulation.csv", "flight": "table3_flight.csv"}[table]
    text = (resources.files("encounters.campaign") / "paper_reference" / name).read_text(encoding="utf-8")
    out = {}
    for row in csv.DictReader(io.StringIO(text)):
        viol_n, viol_v = _num(row["violations_nominal"]), _num(row["violations_visafe"])
        out[row["scenario"]] = PaperRow(
            label=row["scenario"],
            sep_nominal_mean_m=_num(row["sep_min_nominal_mean_m"]),
            sep_nominal_std_m=_num(row["sep_min_nominal_std_m"]),
            sep_visafe_mean_m=_num(row["sep_min_visafe_mean_m"]),
            sep_visafe_std_m=_num(row["sep_min_visafe_std_m"]),
            p_nmac_nominal=_num(row["p_nmac_nominal"]),
            p_nmac_visafe=_num(row["p_nmac_visafe"]),
            risk_ratio_visafe=_num(row["risk_ratio_visafe"]),
            violations_nominal=None if viol_n is None else int(viol_n),
            violations_visafe=None if viol_v is None else int(viol_v),
        )
    return out


# ---------------------------------------------------------------------------------------------
# Rows


def policy_stats(policy: str, records: Sequence[RunRecord]) -> PolicyStats | None:
    """Compute one policy's columns over its records (None when there are none)."""
    results = [r.result for r in records if r.result is not None]
    if not results:
        return None
    sep = np.array([r.separation_min_m for r in results], dtype=float)
    hroc = np.array([r.hroc_mps for r in results if r.hroc_mps is not None], dtype=float)
    nmac = sum(bool(r.nmac) for r in results)
    viol = sum(bool(r.loss_of_separation) for r in results)
    n = len(results)
    return PolicyStats(
        policy=policy, runs=n,
        sep_mean_m=float(np.mean(sep)),
        sep_std_m=float(np.std(sep, ddof=1)) if n > 1 else 0.0,
        sep_ci_m=mean_interval(sep),
        nmac=nmac, p_nmac=nmac / n, p_nmac_ci=clopper_pearson(nmac, n),
        violations=viol, violation_rate_ci=clopper_pearson(viol, n),
        hroc_runs=int(hroc.size),
        hroc_mean_mps=float(np.mean(hroc)) if hroc.size else None,
        hroc_std_mps=(float(np.std(hroc, ddof=1)) if hroc.size > 1 else 0.0)
        if hroc.size else None,
        hroc_ci_mps=mean_interval(hroc) if hroc.size else None,
    )


def _pair_key(r: RunRecord) -> tuple[str, str, int, int]:
    return (r.key.scenario, r.key.weather, r.key.run_index, r.key.seed)


def make_row(label: str, level: str, records: Sequence[RunRecord],
             paper: PaperRow | None = None) -> TableRow:
    """One row over the records (ok runs of any policies)."""
    by_policy = {p: [r for r in records if r.key.policy == p] for p in POLICY_ORDER}
    nominal = {_pair_key(r): bool(r.result.nmac) for r in by_policy["nominal"] if r.result}
    visafe = {_pair_key(r): bool(r.result.nmac) for r in by_policy["visafe"] if r.result}
    shared = nominal.keys() & visafe.keys()
    cells = [0, 0, 0, 0]
    for k in shared:
        v, n = visafe[k], nominal[k]
        cells[0 if (v and n) else 1 if v else 2 if n else 3] += 1
    if shared:
        rr, rr_ci, method = paired_risk_ratio(*cells)
    else:
        rr, rr_ci, method = None, None, "unpaired"
    return TableRow(label, level, policy_stats("nominal", by_policy["nominal"]),
                    policy_stats("visafe", by_policy["visafe"]), len(shared),
                    (cells[0], cells[1], cells[2], cells[3]), rr, rr_ci, method, paper)


def compute_tables(records: Iterable[RunRecord], reference: str = "simulation") -> Tables:
    """Every row of the batch's ok records, with the paper's figures attached where it has them.

    The horizon rows aggregate every card with an above/below twin; they carry the paper's
    above/below figures only when those cards are exactly E1-E3, as in the paper.
    """
    recs = [r for r in records if r.status == "ok" and r.result is not None]
    paper = paper_reference(reference)
    scen: dict[tuple[str, str], list[RunRecord]] = {}
    groups: dict[str, list[RunRecord]] = {}
    horizons: dict[str, list[RunRecord]] = {}
    for r in recs:
        scen.setdefault((r.key.scenario, r.key.weather), []).append(r)
        groups.setdefault(r.info.group_id, []).append(r)
        if r.info.paired:
            horizons.setdefault(r.info.horizon, []).append(r)
    scenario_rows = tuple(make_row(f"{s}/{w}", "scenario", rs)
                          for (s, w), rs in sorted(scen.items()))
    summary = [make_row(g, "group", rs, paper.get(g)) for g, rs in sorted(groups.items())]
    for horizon in ("above", "below"):
        rs = horizons.get(horizon)
        if not rs:
            continue
        members = sorted({r.info.group_id for r in rs})
        ref = paper.get(f"{horizon}_horizon_E1_E2_E3") if tuple(members) == PAPER_GROUPS else None
        summary.append(make_row(f"{horizon} horizon ({', '.join(members)})", "horizon", rs, ref))
    return Tables(scenario_rows, tuple(summary))


# ---------------------------------------------------------------------------------------------
# Text and CSV


def _pm(mean: float | None, std: float | None, fmt: str = ".2f") -> str:
    if mean is None or std is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    return f"{mean:{fmt}}±{std:{fmt}}"


def _opt(value: float | int | None, fmt: str = ".3f") -> str:
    return "-" if value is None else format(value, fmt)


HEADER = (f"{'row':<28} {'policy':<8} {'runs':>5}  {'sep min [m]':<13} {'paper':<13} "
          f"{'P(NMAC) [95% CI]':<22} {'paper':<6} {'risk ratio [95% CI]':<23} {'paper':<6} "
          f"{'viol':>5} {'paper':>5}  HROC [m/s] [95% CI]")


def format_rows(rows: Sequence[TableRow]) -> list[str]:
    """Fixed-width lines, one per row and policy, the paper's figures beside ours."""
    lines = []
    for row in rows:
        first = True
        for policy in POLICY_ORDER:
            s = row.policy(policy)
            if s is None:
                continue
            p = row.paper
            if policy == "nominal":
                p_sep = _pm(p.sep_nominal_mean_m, p.sep_nominal_std_m) if p else ""
                p_nmac = _opt(p.p_nmac_nominal) if p else ""
                p_viol = _opt(p.violations_nominal, "d") if p else ""
                rr, p_rr = "", ""
            else:
                p_sep = _pm(p.sep_visafe_mean_m, p.sep_visafe_std_m) if p else ""
                p_nmac = _opt(p.p_nmac_visafe) if p else ""
                p_viol = _opt(p.violations_visafe, "d") if p else ""
                ci = row.risk_ratio_ci.text() if row.risk_ratio_ci else ""
                rr = "-" if row.risk_ratio is None else f"{row.risk_ratio:.3f} {ci}"
                p_rr = _opt(p.risk_ratio_visafe) if p else ""
            hroc = ("-" if s.hroc_mean_mps is None else
                    f"{_pm(s.hroc_mean_mps, s.hroc_std_mps)} {s.hroc_ci_mps.text('.2f')}")
            lines.append(
                f"{row.label if first else '':<28} {policy:<8} {s.runs:>5}  "
                f"{_pm(s.sep_mean_m, s.sep_std_m):<13} {p_sep:<13} "
                f"{s.p_nmac:.3f} {s.p_nmac_ci.text():<16} {p_nmac:<6} {rr:<23} {p_rr:<6} "
                f"{s.violations:>5} {p_viol:>5}  {hroc}")
            first = False
    return lines


def format_tables(tables: Tables, scenarios: bool = False) -> str:
    """Format the paper's rows (and, with ``scenarios``, every scenario row) as text."""
    if not tables.summary and not tables.scenarios:
        return "tables: no finished runs"
    out = ["Table II (ours beside the paper's; risk ratio on paired runs, 95 % intervals)",
           HEADER, "-" * len(HEADER), *format_rows(tables.summary)]
    if scenarios:
        out += ["", "Per scenario (card/weather)", HEADER, "-" * len(HEADER),
                *format_rows(tables.scenarios)]
    return "\n".join(out)


CSV_COLUMNS = (
    "row", "level", "policy", "runs", "sep_min_mean_m", "sep_min_std_m", "sep_min_ci_low_m",
    "sep_min_ci_high_m", "nmac", "p_nmac", "p_nmac_ci_low", "p_nmac_ci_high", "violations",
    "violation_rate_ci_low", "violation_rate_ci_high", "hroc_runs", "hroc_mean_mps",
    "hroc_std_mps", "hroc_ci_low_mps", "hroc_ci_high_mps", "pairs", "risk_ratio",
    "risk_ratio_ci_low", "risk_ratio_ci_high", "risk_ratio_method", "paper_sep_min_mean_m",
    "paper_sep_min_std_m", "paper_p_nmac", "paper_risk_ratio", "paper_violations",
)


def to_csv(rows: Sequence[TableRow]) -> str:
    """CSV text of the rows (one line per row and policy; columns :data:`CSV_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for row in rows:
        for policy in POLICY_ORDER:
            s = row.policy(policy)
            if s is None:
                continue
            p = row.paper
            nominal = policy == "nominal"
            paper = ([p.sep_nominal_mean_m, p.sep_nominal_std_m, p.p_nmac_nominal, None,
                      p.violations_nominal] if nominal else
                     [p.sep_visafe_mean_m, p.sep_visafe_std_m, p.p_nmac_visafe,
                      p.risk_ratio_visafe, p.violations_visafe]) if p else [None] * 5
            rr = [row.risk_ratio, row.risk_ratio_ci.low if row.risk_ratio_ci else None,
                  row.risk_ratio_ci.high if row.risk_ratio_ci else None,
                  row.risk_ratio_method] if not nominal else [None, None, None, ""]
            hci = s.hroc_ci_mps
            w.writerow(_cells([
                row.label, row.level, policy, s.runs, s.sep_mean_m, s.sep_std_m,
                s.sep_ci_m.low, s.sep_ci_m.high, s.nmac, s.p_nmac, s.p_nmac_ci.low,
                s.p_nmac_ci.high, s.violations, s.violation_rate_ci.low,
                s.violation_rate_ci.high, s.hroc_runs, s.hroc_mean_mps, s.hroc_std_mps,
                hci.low if hci else None, hci.high if hci else None, row.pairs, *rr, *paper,
            ]))
    return buf.getvalue()


def _cells(values: list[object]) -> list[str]:
    out = []
    for v in values:
        if v is None:
            out.append("")
        elif isinstance(v, float):
            out.append("" if math.isnan(v) else f"{v:.6g}")
        else:
            out.append(str(v))
    return out
