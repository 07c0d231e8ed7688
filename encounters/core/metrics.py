"""Per-run metrics, accumulated at every physics tick from the truth (DESIGN.md section 9).

The encounter window for HROC opens when the horizontal distance first falls to the window
radius (the card's ``thresholds.encounter_window_m``, by default the intruder's reliable
detection range d_max = 163.2 l) and closes at the closest approach: HROC is the mean of
d_dot over those ticks, the closing part of the encounter (the paper's head-on figures,
-19.25 m/s nominal vs -13.83 m/s ViSafe, are of this kind).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SeparationSummary:
    """What the accumulator found (see :class:`SeparationMetrics`)."""

    separation_min_m: float
    t_cpa_s: float
    vertical_separation_at_cpa_m: float
    p_own_cpa_ned: list[float]
    p_int_cpa_ned: list[float]
    nmac: bool
    hroc_mps: float | None
    closing_at_end: bool


class SeparationMetrics:
    """Streaming separation / NMAC / HROC accumulator for one ownship-intruder pair."""

    def __init__(self, nmac_horizontal_m: float, nmac_vertical_m: float, window_m: float) -> None:
        self.nmac_horizontal_m = nmac_horizontal_m
        self.nmac_vertical_m = nmac_vertical_m
        self.window_m = window_m
        self._min = math.inf
        self._t_cpa = math.nan
        self._dz_cpa = math.nan
        nan3 = (math.nan, math.nan, math.nan)
        self._cpa: tuple[Sequence[float], Sequence[float]] = (nan3, nan3)  # p_own, p_int
        self._nmac = False
        self._window_open = False
        self._d_dots: list[tuple[float, float]] = []  # (time, d_dot) inside the window
        self._last_d_dot = 0.0

    def update(self, time_s: float, p_own: Sequence[float], v_own: Sequence[float],
               p_int: Sequence[float], v_int: Sequence[float]) -> float:
        """Add one truth sample (NED (3,), m and m/s); return the horizontal separation, m.

        Plain float sequences are the fastest argument type.
        """
        dn, de = p_int[0] - p_own[0], p_int[1] - p_own[1]
        d = math.hypot(dn, de)
        dz = abs(p_int[2] - p_own[2])
        d_dot = ((v_int[0] - v_own[0]) * dn + (v_int[1] - v_own[1]) * de) / max(d, 1e-9)
        self._last_d_dot = d_dot
        if d < self._min:
            self._min, self._t_cpa, self._dz_cpa = d, time_s, dz
            self._cpa = (tuple(p_own), tuple(p_int))
        if d < self.nmac_horizontal_m and dz < self.nmac_vertical_m:
            self._nmac = True
        if d <= self.window_m:
            self._window_open = True
        if self._window_open:
            self._d_dots.append((time_s, d_dot))
        return d

    def summary(self) -> SeparationSummary:
        """The metrics of the samples seen so far."""
        closing = [v for t, v in self._d_dots if t <= self._t_cpa]
        return SeparationSummary(
            separation_min_m=self._min,
            t_cpa_s=self._t_cpa,
            vertical_separation_at_cpa_m=self._dz_cpa,
            p_own_cpa_ned=[float(x) for x in self._cpa[0]],
            p_int_cpa_ned=[float(x) for x in self._cpa[1]],
            nmac=self._nmac,
            hroc_mps=float(np.mean(closing)) if closing else None,
            closing_at_end=self._last_d_dot < 0.0,
        )
