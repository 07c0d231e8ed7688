"""``visafe-sim report DIR``: a self-contained HTML report of a batch directory.

Written from the store alone (``DIR/results.sqlite``) and the trajectory logs the batch kept
(``DIR/logs/*.parquet``, the first run of each scenario/weather/policy by default). One HTML
file, ``DIR/report.html``, with every image embedded as a base64 PNG (matplotlib, Agg) and
the tables also embedded as CSV downloads; the same CSVs are written beside it
(``tables_summary.csv``, ``tables_scenarios.csv``). Sections: the batch, the paper's Table II
beside ours, separation-minimum histograms per paper scenario, HROC by geometry and by
weather, P(NMAC) by weather, example trajectories with d(t) and the CBF's h(t), every
scenario row, and the runs that failed; after Table II the standards' table (loss of well
clear, LoWC ratio, NMAC under the chosen definition, alerts:
:mod:`encounters.campaign.standards_tables`), also written as ``tables_standards.csv``.

The store is opened read-only (SQLite ``mode=ro``): a report never writes into the store it
reads. A directory without a store, a file that is not a results store (an empty
``results.sqlite``, say) or a store with no run is an error (exit 2, "no runs to report"): a
report of nothing would look like a batch that found nothing. The output files are checked
before the store is read.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from encounters.campaign.standards_tables import (
    compute_standards_tables,
    standards_section_html,
    standards_to_csv,
)
from encounters.campaign.store import STORE_FILE, ResultStore, RunRecord, StoreError
from encounters.campaign.tables import (
    POLICY_ORDER,
    TableRow,
    Tables,
    clopper_pearson,
    compute_tables,
    mean_interval,
    to_csv,
)
from encounters.core.errors import VisafeSimError
from encounters.core.output_paths import check_output_file

REPORT_FILE = "report.html"
STANDARDS_CSV = "tables_standards.csv"  # the standards' rows, summary then per scenario
MAX_EXAMPLES = 6
COLORS = {"nominal": "tab:red", "visafe": "tab:blue"}

CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;font-size:12px;margin:0.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}
th{background:#f0f0f0} td.l{text-align:left} tr.paper td{color:#777;font-style:italic}
pre{background:#f7f7f7;padding:0.8em;font-size:12px;overflow-x:auto}
.fail{color:#b00;font-weight:bold} .pass{color:#070;font-weight:bold}
img{max-width:100%}
"""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> str:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(fig: Any, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'


def _f(value: float | None, fmt: str = ".2f") -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else format(value, fmt)


def table_html(rows: Sequence[TableRow]) -> str:
    """Render the rows as an HTML table, ours then the paper's line (in grey) if it has one."""
    head = ("<tr><th>row</th><th>policy</th><th>runs</th><th>sep min mean±std [m]</th>"
            "<th>95 % CI of mean</th><th>P(NMAC)</th><th>95 % CI (Clopper-Pearson)</th>"
            "<th>risk ratio</th><th>95 % CI (paired)</th><th>violations</th>"
            "<th>HROC mean±std [m/s]</th><th>95 % CI</th></tr>")
    out = ["<table>", head]
    for row in rows:
        for policy in POLICY_ORDER:
            s = row.policy(policy)
            if s is None:
                continue
            rr = ci = ""
            if policy == "visafe":
                rr = _f(row.risk_ratio, ".3f")
                ci = (f"{row.risk_ratio_ci.text()} {row.risk_ratio_method}"
                      if row.risk_ratio_ci else row.risk_ratio_method)
            hroc_ci = s.hroc_ci_mps.text(".2f") if s.hroc_ci_mps else "-"
            out.append(
                f"<tr><td class=l>{html.escape(row.label)}</td><td class=l>{policy}</td>"
                f"<td>{s.runs}</td><td>{s.sep_mean_m:.2f}±{s.sep_std_m:.2f}</td>"
                f"<td>{s.sep_ci_m.text('.2f')}</td><td>{s.p_nmac:.3f}</td>"
                f"<td>{s.p_nmac_ci.text()}</td><td>{rr}</td><td>{ci}</td>"
                f"<td>{s.violations}</td>"
                f"<td>{_f(s.hroc_mean_mps)}±{_f(s.hroc_std_mps)}</td><td>{hroc_ci}</td></tr>")
            p = row.paper
            if p is not None:
                nominal = policy == "nominal"
                mean = p.sep_nominal_mean_m if nominal else p.sep_visafe_mean_m
                std = p.sep_nominal_std_m if nominal else p.sep_visafe_std_m
                pn = p.p_nmac_nominal if nominal else p.p_nmac_visafe
                viol = p.violations_nominal if nominal else p.violations_visafe
                prr = "" if nominal else _f(p.risk_ratio_visafe, ".3f")
                out.append(
                    f"<tr class=paper><td class=l>paper</td><td class=l>{policy}</td><td></td>"
                    f"<td>{_f(mean)}±{_f(std)}</td><td></td><td>{_f(pn, '.3f')}</td><td></td>"
                    f"<td>{prr}</td><td></td><td>{'-' if viol is None else viol}</td>"
                    f"<td></td><td></td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _by(records: Sequence[RunRecord], attr: str) -> dict[str, dict[str, list[RunRecord]]]:
    out: dict[str, dict[str, list[RunRecord]]] = {}
    for r in records:
        value = getattr(r.info, attr) if hasattr(r.info, attr) else getattr(r.key, attr)
        out.setdefault(str(value), {}).setdefault(r.key.policy, []).append(r)
    return out


def fig_separation_histograms(records: Sequence[RunRecord]) -> Any:
    """Histograms of the separation minimum per paper scenario, both policies, d_thr marked."""
    plt = _plt()
    groups = _by(records, "group_id")
    n = max(len(groups), 1)
    cols = min(n, 3)
    n_rows = math.ceil(n / cols)
    fig, axes = plt.subplots(n_rows, cols, figsize=(5 * cols, 3.4 * n_rows), squeeze=False)
    for ax, (group, by_policy) in zip(axes.flat, sorted(groups.items()), strict=False):
        values = [r.result.separation_min_m for rs in by_policy.values() for r in rs]
        bins = np.linspace(0.0, max(max(values), 1.0) * 1.05, 31)
        for policy in POLICY_ORDER:
            rs = by_policy.get(policy, [])
            if rs:
                ax.hist([r.result.separation_min_m for r in rs], bins=bins, alpha=0.55,
                        color=COLORS[policy], label=f"{policy} ({len(rs)})")
        d_thr = next(iter(by_policy.values()))[0].result.d_thr_m
        ax.axvline(d_thr, color="k", ls="--", lw=1, label=f"d_thr {d_thr:g} m")
        ax.set_title(group)
        ax.set_xlabel("separation minimum [m]")
        ax.set_ylabel("runs")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(groups):]:
        ax.axis("off")
    fig.tight_layout()
    return fig


def fig_bars(records: Sequence[RunRecord], attr: str, quantity: str) -> Any:
    """Bars of mean HROC (t interval) or P(NMAC) (Clopper-Pearson) by ``attr``, per policy."""
    plt = _plt()
    groups = _by(records, attr)
    names = sorted(groups)
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(names) + 2), 3.6))
    width = 0.38
    for j, policy in enumerate(POLICY_ORDER):
        means, lows, highs, xs = [], [], [], []
        for i, name in enumerate(names):
            rs = groups[name].get(policy, [])
            if quantity == "hroc":
                v = np.array([r.result.hroc_mps for r in rs if r.result.hroc_mps is not None])
                if not v.size:
                    continue
                ci = mean_interval(v)
                mean = float(np.mean(v))
            else:
                if not rs:
                    continue
                k = sum(r.result.nmac for r in rs)
                ci = clopper_pearson(k, len(rs))
                mean = k / len(rs)
            xs.append(i + (j - 0.5) * width)
            means.append(mean)
            lows.append(mean - ci.low)
            highs.append(ci.high - mean)
        if xs:
            ax.bar(xs, means, width, yerr=[lows, highs], capsize=3, color=COLORS[policy],
                   alpha=0.75, label=policy)
    ax.set_xticks(range(len(names)), names, rotation=30 if len(names) > 4 else 0, ha="right"
                  if len(names) > 4 else "center")
    ax.set_ylabel("mean HROC [m/s] (negative = closing)" if quantity == "hroc" else "P(NMAC)")
    ax.set_title(f"{'HROC' if quantity == 'hroc' else 'P(NMAC)'} by {attr.replace('_id', '')} "
                 "(95 % intervals)")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_example(log: dict[str, np.ndarray], record: RunRecord) -> Any:
    """Top-down trajectories, d(t) (whole range, d_thr and the CPA labelled) and h(t) of one kept run."""
    from encounters.core.plots import draw_separation

    plt = _plt()
    r = record.result
    fig, (ax_map, ax_d, ax_h) = plt.subplots(1, 3, figsize=(14, 3.8),
                                             gridspec_kw={"width_ratios": [1.3, 1, 1]})
    ax_map.plot(log["own_e"], log["own_n"], color="tab:blue", label="ownship")
    ax_map.plot(log["int_e"], log["int_n"], color="tab:red", label="intruder")
    ax_map.plot(log["own_e"][:1], log["own_n"][:1], "o", color="tab:blue")
    ax_map.plot(log["int_e"][:1], log["int_n"][:1], "o", color="tab:red")
    k = 1
    while f"int{k}_n" in log:  # the further intruders of a several-intruder run
        ax_map.plot(log[f"int{k}_e"], log[f"int{k}_n"], color="tab:purple", lw=1,
                    label=f"intruder {k}")
        k += 1
    own_cpa, int_cpa = r.p_own_cpa_ned, r.p_int_cpa_ned
    ax_map.plot([own_cpa[1], int_cpa[1]], [own_cpa[0], int_cpa[0]], "k--", lw=1,
                label=f"CPA {r.separation_min_m:.1f} m")
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("East [m]")
    ax_map.set_ylabel("North [m]")
    ax_map.legend(fontsize=8)
    ax_map.set_title(f"{record.key.label()}: {r.outcome.value}, {r.separation_min_m:.1f} m")
    further = []  # the separations from the second and further intruders, if the log has them
    while f"d{len(further) + 1}_true_m" in log:
        k = len(further) + 1
        further.append((log[f"d{k}_true_m"], f"separation from intruder {k}", f"C{k + 3}"))
    draw_separation(ax_d, log["t_s"], log["d_true_m"], r.d_thr_m, r.t_cpa_s, r.separation_min_m,
                    further)
    ax_d.set_label("separation")
    ax_d.set_xlabel("t [s]")
    h = log.get("cbf_h")
    if h is not None and np.isfinite(h).any():
        ax_h.plot(log["t_s"], h, color="tab:purple", label="h(t)")
        ax_h.axhline(0.0, color="k", lw=0.6)
        ax_h.set_ylabel("CBF h")
        ax_h.legend(fontsize=8)
    else:
        ax_h.text(0.5, 0.5, "no CBF (nominal policy)", ha="center", va="center",
                  transform=ax_h.transAxes)
    ax_h.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _examples(out_dir: Path, records: Sequence[RunRecord]) -> list[str]:
    from encounters.core.trajectory_log import read_parquet

    kept = [r for r in records if r.log_path]
    chosen: list[RunRecord] = []
    seen: set[tuple[str, str]] = set()
    for r in kept:  # first kept run per (paper scenario, policy), then anything else
        if (r.info.group_id, r.key.policy) not in seen:
            seen.add((r.info.group_id, r.key.policy))
            chosen.append(r)
    chosen = chosen[:MAX_EXAMPLES]
    parts = []
    for r in chosen:
        path = out_dir / str(r.log_path)
        try:
            log = read_parquet(path)
        except (OSError, ValueError, KeyError) as exc:
            parts.append(f"<p>{html.escape(str(path))}: cannot read ({html.escape(str(exc))})</p>")
            continue
        parts.append(_img(fig_example(log, r), r.key.label()))
    return parts


def _csv_link(name: str, text: str) -> str:
    data = base64.b64encode(text.encode()).decode("ascii")
    return f'<a download="{name}" href="data:text/csv;base64,{data}">{name}</a>'


def build_html(out_dir: Path, records: Sequence[RunRecord], errors: Sequence[RunRecord],
               tables: Tables, manifest: dict[str, Any] | None, title: str,
               preamble: Sequence[tuple[str, str]] = (), sections: Sequence[str] = (),
               scenario_figures: bool = True) -> str:
    """Build the whole report as one HTML string.

    ``sections``: HTML fragments placed after the batch summary, before Table II (the weighted
    estimates of a sample set, the results of a falsification search). ``scenario_figures``
    False leaves out the per-scenario separation histograms and example trajectories (for
    batches of one run per drawn card, where they would be hundreds of one-run panels).
    """
    summary_csv, scen_csv = to_csv(tables.summary), to_csv(tables.scenarios)
    body = [f"<h1>{html.escape(title)}</h1>"]
    for heading, text in preamble:
        body += [f"<h2>{html.escape(heading)}</h2>", f"<pre>{html.escape(text)}</pre>"]
    spec = (manifest or {}).get("spec", {})
    n_pol = {p: sum(r.key.policy == p for r in records) for p in POLICY_ORDER}
    body += ["<h2>Batch</h2>", "<pre>" + html.escape(
        f"directory   {out_dir}\n"
        f"finished    {len(records)} runs ({', '.join(f'{k} {v}' for k, v in n_pol.items())})"
        f", {len(errors)} failed\n"
        f"spec        {json.dumps(spec, sort_keys=True)}") + "</pre>"]
    body += list(sections)
    body += ["<h2>Table II: ours beside the paper's</h2>",
             "<p>Separation minimum is horizontal; P(NMAC) with exact Clopper-Pearson 95 % "
             "intervals; the risk ratio is P(NMAC | ViSafe) / P(NMAC | nominal) on paired runs "
             "(same seed), exact when every nominal run is an NMAC, else a paired bootstrap; "
             "grey rows are the paper's Table II.</p>",
             table_html(tables.summary),
             f"<p>Download: {_csv_link('tables_summary.csv', summary_csv)}, "
             f"{_csv_link('tables_scenarios.csv', scen_csv)}</p>"]
    body += standards_section_html(records)
    if records:
        if scenario_figures:
            body += ["<h2>Separation minimum</h2>",
                     _img(fig_separation_histograms(records), "separation histograms")]
        body += ["<h2>HROC by geometry</h2>", _img(fig_bars(records, "geometry", "hroc"), "hroc"),
                 "<h2>HROC by weather</h2>", _img(fig_bars(records, "weather", "hroc"), "hroc"),
                 "<h2>P(NMAC) by weather</h2>",
                 _img(fig_bars(records, "weather", "p_nmac"), "p_nmac")]
        if scenario_figures:
            examples = _examples(out_dir, records)
            body += ["<h2>Example trajectories, d(t) and h(t)</h2>"]
            body += examples or ["<p>No trajectory logs were kept (batch --keep-logs 0).</p>"]
    body += ["<h2>Every scenario</h2>", table_html(tables.scenarios)]
    if errors:
        body += ["<h2>Failed runs (retried by batch --resume)</h2>", "<pre>" + "\n".join(
            html.escape(f"{r.key.label()} (attempts {r.attempts}): {r.error.splitlines()[0]}")
            for r in errors[:200]) + "</pre>"]
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title><style>{CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_report(out_dir: Path, path: Path | None = None, title: str | None = None,
                 preamble: Sequence[tuple[str, str]] = ()) -> Path:
    """Write ``report.html`` and the tables' CSVs for the batch in ``out_dir``; return the path.

    Raises :class:`VisafeSimError` (exit 2) when there is no store, it holds no run, or an
    output cannot be written (checked before the store is read).
    """
    if not ResultStore.exists_in(out_dir):
        raise VisafeSimError(f"{out_dir}: no batch here (no {STORE_FILE}); run "
                             "visafe-sim batch ... --out DIR first")
    target = path or out_dir / REPORT_FILE
    check_output_file(target, "--output" if path is not None else "report")
    for name in ("tables_summary.csv", "tables_scenarios.csv", STANDARDS_CSV):
        check_output_file(out_dir / name, "report")
    with ResultStore.in_dir_read_only(out_dir) as store:
        if store.row_count() == 0:
            raise StoreError(f"{store.path}: no runs to report (the store holds no run); run "
                             "visafe-sim batch ... --out DIR first")
        records = store.ok_records()
        errors = list(store.records("error"))
        manifest = store.manifest()
    tables = compute_tables(records)
    try:
        _write_atomic(out_dir / "tables_summary.csv", to_csv(tables.summary))
        _write_atomic(out_dir / "tables_scenarios.csv", to_csv(tables.scenarios))
        _write_atomic(out_dir / STANDARDS_CSV,
                      standards_to_csv(sum(compute_standards_tables(records)[::-1], ())))
        _write_atomic(target, build_html(out_dir, records, errors, tables, manifest,
                                         title or f"ViSafe encounter batch: {out_dir.name}",
                                         preamble))
    except OSError as exc:
        raise VisafeSimError(f"{target}: cannot write the report: {exc}") from None
    return target


