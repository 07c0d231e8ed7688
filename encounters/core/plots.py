"""Plots of one run: top-down trajectories and, with the safety filter, h(t) and its bound."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from encounters.core.results import EncounterResult  # noqa: E402
from encounters.core.trajectory_log import COLUMNS, TrajectoryLog  # noqa: E402


def _plot_no_trajectory(result: EncounterResult, path: Path) -> None:
    """Write a PNG that says the run has no logged row (it ended before its first control step)."""
    fig, ax = plt.subplots(figsize=(9, 3), dpi=100)
    ax.axis("off")
    why = result.message or "no row was logged"
    if len(why) > 110:
        why = why[:107] + "..."
    ax.text(0.5, 0.62, f"{result.card_id} run {result.run_index}: {result.policy}, "
            f"{result.outcome.value}", ha="center", va="center", transform=ax.transAxes)
    ax.text(0.5, 0.38, f"no trajectory ({result.duration_s:.1f} s simulated): {why}",
            ha="center", va="center", fontsize=8, wrap=True, transform=ax.transAxes)
    fig.savefig(path)
    plt.close(fig)


def plot_run(log: TrajectoryLog, result: EncounterResult, path: Path) -> None:
    """Write a PNG: top-down trajectories (East right, North up) beside d(t) and the CBF's h(t).

    A log without rows (a run whose autopilot failed during the set-up) gives a PNG that says
    so and why.
    """
    if len(log) == 0:
        _plot_no_trajectory(result, path)
        return
    data = log.as_array()
    col = {name: data[:, i] for i, name in enumerate(COLUMNS)}
    fig, (ax_map, ax_d, ax_h) = plt.subplots(1, 3, figsize=(15, 5), dpi=100,
                                             gridspec_kw={"width_ratios": [1.3, 1, 1]})
    ax_map.plot(col["own_e"], col["own_n"], label="ownship", color="tab:blue")
    ax_map.plot(col["int_e"], col["int_n"], label="intruder", color="tab:red")
    ax_map.plot(col["own_e"][0], col["own_n"][0], "o", color="tab:blue")
    ax_map.plot(col["int_e"][0], col["int_n"][0], "o", color="tab:red")
    own_cpa, int_cpa = result.p_own_cpa_ned, result.p_int_cpa_ned
    ax_map.plot([own_cpa[1], int_cpa[1]], [own_cpa[0], int_cpa[0]], "k--", lw=1,
                label=f"CPA {result.separation_min_m:.1f} m")
    circle = plt.Circle((own_cpa[1], own_cpa[0]), result.d_thr_m, fill=False, ls=":",
                        color="gray", label=f"d_thr {result.d_thr_m:g} m")
    ax_map.add_patch(circle)
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("East, m")
    ax_map.set_ylabel("North, m")
    ax_map.set_title(f"{result.card_id} run {result.run_index}: {result.policy}, {result.outcome.value}")
    ax_map.legend(loc="best", fontsize=8)
    ax_map.grid(True, alpha=0.3)

    ax_d.plot(col["t_s"], col["d_true_m"], label="horizontal separation")
    ax_d.axhline(result.d_thr_m, color="gray", ls=":", label="d_thr")
    ax_d.set_xlabel("t, s")
    ax_d.set_ylabel("m")
    ax_d.set_ylim(0, max(4 * result.d_thr_m, 1.0))
    ax_d2 = ax_d.twinx()
    ax_d2.plot(col["t_s"], np.hypot(col["own_vn"], col["own_ve"]), color="tab:green", lw=1,
               label="ownship speed")
    ax_d2.set_ylabel("ownship speed, m/s", color="tab:green")
    ax_d.legend(loc="upper right", fontsize=8)
    ax_d.grid(True, alpha=0.3)

    if np.isfinite(col["cbf_h"]).any():
        ax_h.plot(col["t_s"], col["cbf_h"], label="h (safe when <= 0)")
        ax_h.plot(col["t_s"], col["cbf_bound"], label="CBF row bound", lw=1)
        active = col["cbf_active"] > 0.5
        ax_h.fill_between(col["t_s"], 0, 1, where=active, transform=ax_h.get_xaxis_transform(),
                          color="orange", alpha=0.2, label="CBF active")
        ax_h.axhline(0.0, color="k", lw=0.5)
        ax_h.legend(loc="best", fontsize=8)
    else:
        ax_h.text(0.5, 0.5, "no safety filter in this run", ha="center", va="center",
                  transform=ax_h.transAxes)
    ax_h.set_xlabel("t, s")
    ax_h.set_title("CBF diagnostics")
    ax_h.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_estimate(log: TrajectoryLog, result: EncounterResult, path: Path) -> None:
    """Write a PNG of the fused estimate against the truth: d (m), theta (deg), d_dot (m/s).

    A log without rows gives a PNG that says so (as :func:`plot_run`).
    """
    if len(log) == 0:
        _plot_no_trajectory(result, path)
        return
    data = log.as_array()
    col = {name: data[:, i] for i, name in enumerate(COLUMNS)}
    t = col["t_s"]
    theta_true = np.degrees(np.arctan2(col["int_e"] - col["own_e"], col["int_n"] - col["own_n"]))
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), dpi=100, sharex=True)
    pairs = [
        (col["d_true_m"], col["est_d_m"], "horizontal distance d, m"),
        (theta_true, np.degrees(col["est_theta_rad"]), "azimuth theta, deg"),
        (col["d_dot_true_mps"], col["est_d_dot_mps"], "d_dot, m/s"),
    ]
    for ax, (truth, est, label) in zip(axes, pairs, strict=True):
        ax.plot(t, truth, color="k", lw=1, label="truth")
        ax.plot(t, est, ".", ms=2, color="tab:orange", label=f"estimate ({result.perception})")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylim(0, min(float(np.nanmax(col["d_true_m"])), 1.5 * result.encounter_window_m))
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t, s")
    axes[0].set_title(f"{result.card_id} run {result.run_index}: estimate vs truth")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
