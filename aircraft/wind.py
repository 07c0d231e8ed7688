"""Wind given to every aircraft through JSBSim's atmosphere."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Wind:
    """Steady wind plus optional turbulence.

    Attributes:
        from_deg: direction the wind blows FROM, deg from North towards East (meteorological).
        speed_mps: steady wind speed, m/s (>= 0).
        turbulence_mps: turbulence intensity (rms gust), m/s; 0 disables it.
    """

    from_deg: float = 0.0
    speed_mps: float = 0.0
    turbulence_mps: float = 0.0

    @property
    def v_ned(self) -> np.ndarray:
        """(3,) air-mass velocity in NED (where the wind blows TO), m/s."""
        to_rad = np.radians(self.from_deg + 180.0)
        return np.array([self.speed_mps * np.cos(to_rad), self.speed_mps * np.sin(to_rad), 0.0])


CALM = Wind()
