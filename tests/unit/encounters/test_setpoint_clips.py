"""The run's setpoint_clips counts the setpoints the embedded ownship clipped to its envelope."""

from __future__ import annotations

import dataclasses

from encounters.core import loop
from encounters.core.cards import load_card
from encounters.core.loop import run_encounter

SHORT = ("intruder.time_to_cpa_s=6", "thresholds.run_after_cpa_s=1", "perception.mode=truth")


class _OverspeedOwnship:
    """TEST DOUBLE around the embedded ownship: every setpoint's velocity times ten (50-100 m/s)."""

    def __init__(self, inner) -> None:
        self._inner = inner
        self.sent = 0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def send_setpoint(self, setpoint, tick: int) -> None:
        self.sent += 1
        self._inner.send_setpoint(dataclasses.replace(setpoint, v_ned=setpoint.v_ned * 10.0), tick)


def test_clipped_setpoints_are_counted_and_in_envelope_ones_are_not():
    card = load_card("E1-above", list(SHORT))
    plain = run_encounter(card, "visafe", run_index=1).result
    assert plain.setpoint_clips == 0  # the converter keeps ViSafe's commands inside the envelope
    doubles: list[_OverspeedOwnship] = []

    def factory(c, seeds):
        doubles.append(_OverspeedOwnship(loop.embedded_ownship(c, seeds)))
        return doubles[-1]

    fast = run_encounter(card, "visafe", run_index=1, ownship_factory=factory).result
    assert doubles and doubles[0].sent > 0
    # the fast ones clipped and counted (a setpoint near zero stays inside even times ten)
    assert doubles[0].sent / 2 < fast.setpoint_clips <= doubles[0].sent
