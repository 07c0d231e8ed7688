"""HTML reports of importance-sampled estimates and falsification searches.

Each is the batch report of :mod:`encounters.campaign.report` over the runs flown (Table II,
the standards table, separation and HROC figures, every scenario), one self-contained HTML
file, with its own sections first:

- :func:`write_sample_report` (``visafe-sim sample --run``, ``visafe-sim report SAMPLE_DIR``):
  the weighted table under the target model (P(NMAC), P(loss of separation) with intervals,
  effective sample size, paired risk ratio) and the distribution of the importance weights;
  the batch tables below it count the drawn runs unweighted (for a proposal's draws they are
  not the target's rates, and the page says so);
- :func:`write_falsify_report` (``visafe-sim falsify``): the search's counts (runs to the first
  failure, failures per 1,000 runs, the target's failure probability from the search's runs),
  which parameters matter, scatter plots of failures against non-failures over the two
  parameters that matter most and over each parameter against the failure score, the failure
  count per generation, and the most likely failure's trajectory (flown again from its card:
  the same card and seed give the same run); the batch tables are over every generation's runs.
"""

from __future__ import annotations

import html
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from encounters.campaign.report import _img, _plt, fig_example
from encounters.core.errors import VisafeSimError

SAMPLE_REPORT = "report.html"
FALSIFY_REPORT = "report.html"
MOST_LIKELY_LOG = "most_likely_failure.parquet"


def _write(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        raise VisafeSimError(f"{path}: cannot write the report: {exc}") from None
    return path


def _rate_cells(r: Any) -> str:
    ci = "no interval" if r.low is None else f"[{r.low:.4g}, {r.high:.4g}]"
    return f"<td>{r.estimate:.4g}</td><td>{ci}</td><td>{r.failures}</td>"


def estimates_table_html(est: Any) -> str:
    """The weighted estimates (:class:`encounters.campaign.importance.Estimates`) as a table."""
    rows = ["<table><tr><th>policy</th><th>runs</th><th>ESS</th><th>P(NMAC)</th><th>95 % CI</th>"
            "<th>NMAC runs</th><th>P(LoS)</th><th>95 % CI</th><th>LoS runs</th><th>method</th></tr>"]
    for policy, ev in est.rates.items():
        n = ev["nmac"]
        rows.append(f"<tr><td class='l'>{html.escape(policy)}</td><td>{n.runs}</td>"
                    f"<td>{n.ess:.1f}</td>{_rate_cells(n)}{_rate_cells(ev['loss_of_separation'])}"
                    f"<td class='l'>{n.method}</td></tr>")
    rows.append("</table>")
    r = est.risk_ratio
    if r is not None:
        text = "undefined (no nominal NMAC)" if r.estimate is None else \
            f"{r.estimate:.4g} [{r.low:.4g}, {r.high:.4g}] (delta method)"
        rows.append(f"<p>Risk ratio P(NMAC | ViSafe) / P(NMAC | nominal) over {r.pairs} paired "
                    f"runs: {html.escape(text)}</p>")
    if est.errors:
        rows.append(f"<p class='fail'>{est.errors} run(s) ended in an error and are left out.</p>")
    return "\n".join(rows)


def _batch_page(stores: Sequence[Path], title: str, sections: Sequence[str]) -> str:
    """The batch report over the runs of ``stores`` (batch directories) with ``sections`` first."""
    from encounters.campaign.report import build_html
    from encounters.campaign.store import ResultStore
    from encounters.campaign.tables import compute_tables

    records: list[Any] = []
    errors: list[Any] = []
    manifest = None
    for d in stores:
        if not ResultStore.exists_in(d):
            continue
        with ResultStore.in_dir_read_only(d) as store:
            records += store.ok_records()
            errors += list(store.records("error"))
            manifest = manifest or store.manifest()
    return build_html(stores[0], records, errors, compute_tables(records), manifest, title,
                      sections=sections, scenario_figures=False)


def write_sample_report(out_dir: Path, samples: Sequence[Any], est: Any, meta: dict[str, Any]) -> Path:
    """Write ``out_dir/report.html`` for a flown sample set (runs in ``out_dir/runs``); its path."""
    plt = _plt()
    w = np.array([s.weight for s in samples])
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist(np.log10(np.maximum(w, 1e-300)), bins=40, color="tab:gray")
    ax.set_xlabel("log10 importance weight")
    ax.set_ylabel("draws")
    ax.set_title(f"weights of {len(w)} draws (ESS {est.ess:.1f})")
    fig.tight_layout()
    weighted = not np.allclose(w, 1.0)
    body = ["<h2>Model and draws</h2>", "<pre>" + html.escape(json.dumps(meta, indent=2)) + "</pre>",
            "<h2>Weighted estimates under the target model</h2>",
            "<p>P = mean of w I over the runs; 95 % intervals: Clopper-Pearson with unit weights "
            "(plain Monte Carlo), else the normal approximation of the weighted mean; ESS = "
            "(sum w)^2 / sum w^2.</p>", estimates_table_html(est),
            "<h2>Importance weights</h2>", _img(fig, "weights")]
    if weighted:
        body.append("<p class='fail'>The batch tables below count the proposal's draws "
                    "unweighted: they describe the runs flown, not the target model; its rates "
                    "are the weighted estimates above.</p>")
    from encounters.campaign.importance import RUNS_DIR

    return _write(out_dir / SAMPLE_REPORT, _batch_page(
        [out_dir / RUNS_DIR], f"Importance-sampled risk: {out_dir.name}", body))


def _influence_html(influence: Sequence[dict[str, Any]]) -> str:
    rows = ["<table><tr><th>parameter</th><th>distance from the target</th><th>failures</th></tr>"]
    for d in influence:
        where = f"[{d['failure_min']:.4g}, {d['failure_max']:.4g}], mean {d['failure_mean']:.4g}" \
            if d["kind"] == "continuous" else json.dumps(d["failures"])
        rows.append(f"<tr><td class='l'>{html.escape(d['variable'])}</td><td>{d['distance']:.3f}</td>"
                    f"<td class='l'>{html.escape(where)}</td></tr>")
    return "\n".join(rows) + "</table>"


def _fig_scatter(result: Any, names: Sequence[str]) -> Any:
    plt = _plt()
    judged = [r for r in result.runs if r.failed is not None]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for failed, color, label in ((False, "tab:gray", "no failure"), (True, "tab:red", "failure")):
        pts = [r for r in judged if r.failed == failed]
        ax.scatter([float(r.draw[names[0]]) for r in pts], [float(r.draw[names[1]]) for r in pts],
                   s=10 if not failed else 18, c=color, alpha=0.6, label=f"{label} ({len(pts)})")
    best = result.most_likely_failure
    if best is not None:
        ax.scatter([float(best.draw[names[0]])], [float(best.draw[names[1]])], marker="*", s=200,
                   c="gold", edgecolors="k", label="most likely failure")
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig_scores(result: Any, names: Sequence[str]) -> Any:
    plt = _plt()
    judged = [r for r in result.runs if r.failed is not None]
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        for failed, color in ((False, "tab:gray"), (True, "tab:red")):
            pts = [r for r in judged if r.failed == failed]
            ax.scatter([float(r.draw[name]) for r in pts], [r.score for r in pts], s=8, c=color,
                       alpha=0.6)
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_xlabel(name, fontsize=8)
        ax.set_yscale("log")
    axes[0][0].set_ylabel("failure score (< 1 fails)")
    fig.tight_layout()
    return fig


def _fig_generations(result: Any) -> Any:
    plt = _plt()
    gens = sorted({r.generation for r in result.runs})
    fails = [sum(1 for r in result.runs if r.generation == g and r.failed) for g in gens]
    size = [sum(1 for r in result.runs if r.generation == g) for g in gens]
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.bar(gens, [f / max(n, 1) for f, n in zip(fails, size, strict=True)], color="tab:red")
    ax.set_xlabel("generation")
    ax.set_ylabel("failure fraction")
    fig.tight_layout()
    return fig


def _trajectory(result: Any, out_dir: Path, run_fn: str | Callable[..., Any] | None) -> list[str]:
    from encounters.campaign.batch import DEFAULT_RUN_FUNCTION, resolve_run_function
    from encounters.campaign.store import RunRecord, TaskInfo, TaskKey
    from encounters.core.cards import load_card
    from encounters.core.trajectory_log import read_parquet

    best = result.most_likely_failure
    if best is None:
        return ["<p>No failure was found: there is no trajectory to show.</p>"]
    card = load_card(best.path)
    run = resolve_run_function(run_fn or DEFAULT_RUN_FUNCTION)(
        card, policy=result.spec.policy, run_index=0, seed=card.seed)
    if getattr(run, "log", None) is None or not hasattr(run.log, "write_parquet"):
        return ["<p>The run function kept no trajectory log.</p>"]
    path = out_dir / MOST_LIKELY_LOG
    run.log.write_parquet(path)
    again = run.result
    note = "" if again.to_json() == best.result.to_json() else \
        "<p class='fail'>Flown again, the run differs from the search's (not bit-identical).</p>"
    key = TaskKey(card.id, card.environment.weather, result.spec.policy, 0, card.seed)
    rec = RunRecord(key, TaskInfo(card.id, card.intruder.geometry, card.intruder.horizon, False,
                                  card.perception.mode), "ok", again, "", None, 0.0, 1)
    return [f"<p>Card {html.escape(str(best.path.name))} (in failures/), flown again: replay with "
            f"<code>visafe-sim run failures/{html.escape(best.path.name)} --policy "
            f"{html.escape(result.spec.policy)}</code>.</p>", note,
            _img(fig_example(read_parquet(path), rec), "most likely failure")]


def write_falsify_report(result: Any, out_dir: Path,
                         run_fn: str | Callable[..., Any] | None = None) -> Path:
    """Write ``out_dir/report.html`` for a search (:class:`encounters.campaign.falsify.SearchResult`)."""
    from encounters.campaign.falsify import parameter_influence, summary_of, target_failure_rate

    s = summary_of(result)
    influence = parameter_influence(result)
    p_target, se_target, _ = target_failure_rate(
        result.model, result.spec.method, result.densities,
        [(r.generation, r.draw, r.failed, r.log_target) for r in result.runs])
    body = ["<h2>Search</h2>", "<pre>" + html.escape(
        f"target      {result.spec.target} ({result.model.source})\n"
        f"policy      {result.spec.policy}; failure {result.spec.failure}; method "
        f"{result.spec.method}\n"
        f"runs        {s['runs']} ({s['errors']} errors) in generations of "
        f"{result.spec.population}; seed {result.spec.seed}\n"
        f"failures    {s['failures']}; runs to the first failure "
        f"{s['runs_to_first_failure'] or 'none found'}; per 1,000 runs "
        f"{s['failures_per_1000']:.1f}\n"
        f"target P    {p_target:.4g} (standard error {se_target:.2g}): the failure probability "
        f"under the target, from these runs weighted by target / sampling density") + "</pre>",
            "<h2>Most likely failure</h2>",
            "<pre>" + html.escape(json.dumps(s["most_likely_failure"], indent=2)) + "</pre>"]
    body += _trajectory(result, out_dir, run_fn)
    body += ["<h2>Which parameters matter</h2>",
             "<p>Kolmogorov-Smirnov distance between the failures' values and the target "
             "distribution (total variation for categories): 0 = failures spread like the "
             "target (does not matter), 1 = confined.</p>",
             _influence_html(influence) if influence else "<p>No failures: nothing to say.</p>"]
    cont = [d["variable"] for d in influence if d["kind"] == "continuous"] or \
        [v.name for v in result.model.continuous]
    if len(cont) >= 2:
        body += ["<h2>Failures and non-failures over the two parameters that matter most</h2>",
                 _img(_fig_scatter(result, cont[:2]), "scatter")]
    if cont:
        body += ["<h2>Failure score against each parameter</h2>",
                 _img(_fig_scores(result, cont[:6]), "scores")]
    body += ["<h2>Failures per generation</h2>", _img(_fig_generations(result), "generations"),
             "<p>The batch tables below are over every run of the search, unweighted (the "
             "search draws where failures are, not from the target).</p>"]
    gens = sorted({r.generation for r in result.runs})
    return _write(out_dir / FALSIFY_REPORT, _batch_page(
        [out_dir / f"gen-{g:03d}" / "runs" for g in gens] or [out_dir],
        f"Falsification: {out_dir.name}", body))
