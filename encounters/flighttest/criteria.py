"""Verdicts of the gates (``check``, ``rehearse``) and the decision rule for probabilities.

A gate never passes on nothing. Every criterion comes out as one of three verdicts:

- ``PASS``: the runs flown show that the criterion holds;
- ``FAIL``: the runs flown show that it does not hold;
- ``INCONCLUSIVE``: the runs flown cannot show it either way (too few runs for a probability,
  or no value to judge: no runs, no finite separation, no run inside the encounter window).

The verdict of a gate is FAIL when any criterion fails, else INCONCLUSIVE when any criterion
is inconclusive, else PASS; exit codes :data:`EXIT_PASS` (0), :data:`EXIT_FAIL` (1),
:data:`EXIT_INCONCLUSIVE` (3); bad input is :data:`EXIT_USAGE` (2).

A probability criterion ``P <= limit`` (e.g. ``expect.p_nmac_max``) is decided on the exact
two-sided 95 % Clopper-Pearson interval [low, high] of k events in n runs, the interval the
tables print, never on the point estimate k/n: PASS when high <= limit, FAIL when low > limit,
INCONCLUSIVE otherwise. So PASS and FAIL each hold with at most 2.5 % probability of being
wrong. ``limit = 0`` can never be shown (high > 0 for any finite n) and ``limit = 1`` always
holds once a run has flown.

The runs that would decide an inconclusive criterion (:func:`runs_to_decide`) are the least
total number of runs N > n at which the bound would decide if the further runs kept the
observed rate k/n (the Clopper-Pearson bounds evaluated at k_N = N k / n through the beta
quantiles, which is the continuous extension of the exact interval). With k = 0 this is exact:
N more-than-n runs with no NMAC at all show PASS. It is an estimate, not a promise: the further
runs may not keep the observed rate. For k > 0 the text also gives the fewest runs that could
show PASS at all (no further event).

The gates also check their output files before any work (:func:`check_output_file`) and write
them atomically (:func:`write_file_atomic`), so that a bad path costs nothing and a gate never
prints a verdict it then fails to record.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from encounters.campaign.tables import CONFIDENCE, clopper_pearson

EXIT_PASS = 0
EXIT_FAIL = 1
EXIT_USAGE = 2
EXIT_INCONCLUSIVE = 3
MAX_RUNS_SEARCHED = 100_000_000


class Verdict(enum.Enum):
    """The verdict of one criterion or of a whole gate."""

    PASS = "PASS"
    FAIL = "FAIL"
    INCONCLUSIVE = "INCONCLUSIVE"

    @property
    def exit_code(self) -> int:
        """The CLI exit code of a gate with this verdict (0, 1 or 3)."""
        return {Verdict.PASS: EXIT_PASS, Verdict.FAIL: EXIT_FAIL,
                Verdict.INCONCLUSIVE: EXIT_INCONCLUSIVE}[self]


def combine(verdicts: Iterable[Verdict]) -> Verdict:
    """Verdict of a gate: FAIL if any fails, else INCONCLUSIVE if any is, else PASS.

    A gate with no verdict at all is INCONCLUSIVE (nothing was judged, so nothing passed).
    """
    seen = set(verdicts)
    if Verdict.FAIL in seen:
        return Verdict.FAIL
    if Verdict.INCONCLUSIVE in seen or not seen:
        return Verdict.INCONCLUSIVE
    return Verdict.PASS


def _upper(k: float, n: float, confidence: float) -> float:
    """Clopper-Pearson upper bound for (possibly non-integer) k events in n runs."""
    from scipy.stats import beta

    if k >= n:
        return 1.0
    return float(beta.ppf(0.5 + confidence / 2, k + 1, n - k))


def _lower(k: float, n: float, confidence: float) -> float:
    """Clopper-Pearson lower bound for (possibly non-integer) k events in n runs."""
    from scipy.stats import beta

    if k <= 0:
        return 0.0
    return float(beta.ppf(0.5 - confidence / 2, k, n - k + 1))


def _least_n(decides: Callable[[int], bool], start: int) -> int | None:
    """Least N >= start with decides(N) (assumed monotone in N), or None past the search cap."""
    if decides(start):
        return start
    lo, hi = start, start
    while not decides(hi):  # exponential search for a deciding N, then bisect
        lo, hi = hi, hi * 2
        if hi > MAX_RUNS_SEARCHED:
            if not decides(MAX_RUNS_SEARCHED):
                return None
            hi = MAX_RUNS_SEARCHED
            break
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if decides(mid):
            hi = mid
        else:
            lo = mid
    return hi


def runs_to_decide(k: int, n: int, limit: float, confidence: float = CONFIDENCE
                   ) -> int | None:
    """Least total runs N > n that decide ``P <= limit`` if the observed rate k/n holds.

    With n = 0 (no rate observed) or k = 0: the least N whose zero-event upper bound is
    <= limit (exact: N runs without an event show PASS). None when no number of runs decides
    it at that rate: the rate equals the limit, the limit is 0 with no event (the upper bound
    never reaches 0) or more than :data:`MAX_RUNS_SEARCHED` runs would be needed.
    """
    if n <= 0 or k == 0:
        if limit <= 0.0:
            return None
        if limit >= 1.0:
            return max(n + 1, 1)
        alpha = 1.0 - confidence
        least = math.ceil(math.log(alpha / 2) / math.log1p(-limit))
        if least > MAX_RUNS_SEARCHED:
            return None
        while _upper(0, least, confidence) > limit:  # guard the closed form's rounding
            least += 1
        while least > 1 and _upper(0, least - 1, confidence) <= limit:
            least -= 1
        return max(least, n + 1)
    rate = k / n
    if rate < limit:
        return _least_n(lambda m: _upper(rate * m, m, confidence) <= limit, n + 1)
    if rate > limit:
        return _least_n(lambda m: _lower(rate * m, m, confidence) > limit, n + 1)
    return None


def runs_to_pass_without_events(k: int, limit: float, confidence: float = CONFIDENCE
                                ) -> int | None:
    """Fewest total runs whose upper bound is <= limit with k events and no further one.

    Fewer runs than this cannot show ``P <= limit`` whatever they give. None if no number can
    (limit <= 0, or more than :data:`MAX_RUNS_SEARCHED`).
    """
    if limit <= 0.0:
        return None
    return _least_n(lambda m: _upper(k, m, confidence) <= limit, max(k, 1))


@dataclass(frozen=True)
class ProbabilityDecision:
    """The decision of ``P <= limit`` from k events in n runs.

    Attributes:
        k, n: events and runs.
        limit: the largest probability allowed, 1.
        low, high: the two-sided Clopper-Pearson interval at ``confidence`` (NaN when n = 0).
        verdict: PASS (high <= limit), FAIL (low > limit) or INCONCLUSIVE.
        runs_needed: for an INCONCLUSIVE verdict, :func:`runs_to_decide` (total runs, not
            further runs); None when decided or when no number of runs decides it.
        detail: one line: counts, interval, verdict's reason and the runs needed.
    """

    k: int
    n: int
    limit: float
    low: float
    high: float
    verdict: Verdict
    runs_needed: int | None
    detail: str


def decide_at_most(k: int, n: int, limit: float, event: str = "NMAC",
                   confidence: float = CONFIDENCE) -> ProbabilityDecision:
    """Decide ``P(event) <= limit`` on the Clopper-Pearson interval of k events in n runs."""
    pct = f"{confidence * 100:g} %"
    if n <= 0:
        need = runs_to_decide(0, 0, limit, confidence)
        text = "no runs: nothing to judge" + (
            f"; at least {need} runs without {event} would show it" if need else "")
        return ProbabilityDecision(k, n, limit, math.nan, math.nan, Verdict.INCONCLUSIVE,
                                   need, text)
    interval = clopper_pearson(k, n, confidence)  # the interval the tables print
    low, high = interval.low, interval.high
    text = f"{k}/{n} {event}, {pct} CI [{low:.3f}, {high:.3f}]"
    if high <= limit:
        return ProbabilityDecision(k, n, limit, low, high, Verdict.PASS, None,
                                   f"{text}: upper bound <= {limit:g}")
    if low > limit:
        return ProbabilityDecision(k, n, limit, low, high, Verdict.FAIL, None,
                                   f"{text}: lower bound > {limit:g}")
    need = runs_to_decide(k, n, limit, confidence)
    text += f": the interval contains {limit:g}, so {n} runs cannot show it either way"
    if limit <= 0.0:
        text += (f"; no number of runs shows P({event}) <= 0 (the upper bound stays above 0)")
    elif need is None:
        text += ("; more runs at the observed rate would not decide it (the rate equals the "
                 "limit)" if k / n == limit else
                 f"; more than {MAX_RUNS_SEARCHED:,} runs would be needed")
    elif k == 0:
        text += f"; {need} runs in all without {event} would show it"
    else:
        way = "hold" if k / n < limit else "fail"
        text += (f"; about {need} runs in all would show it {way}s if the observed rate "
                 f"{k / n:.3f} held")
        least = runs_to_pass_without_events(k, limit, confidence)
        if k / n < limit and least is not None:
            text += f" (at least {least} even with no further {event})"
    return ProbabilityDecision(k, n, limit, low, high, Verdict.INCONCLUSIVE, need, text)


