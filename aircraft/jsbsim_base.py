"""One JSBSim instance per aircraft, loaded from the models shipped inside this package.

Owns the conversions between JSBSim's properties (feet, geodetic) and the site's NED frame.
Airframe classes build on it and add their flight control.
"""

from __future__ import annotations

import os
from pathlib import Path

import jsbsim
import numpy as np

from aircraft.base import AircraftError
from aircraft.geodesy import FEET_PER_METRE, Site
from aircraft.state import AircraftState
from aircraft.wind import Wind

MODELS_ROOT = Path(__file__).resolve().parent / "models"
"""JSBSim root directory: ``aircraft/<model>/<model>.xml``, ``engine/``, ``systems/``."""

_FT = 0.3048

_STATE_PROPERTIES = (
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
)


class JSBSimAircraft:
    """A JSBSim FDM of one model, stepped at a fixed dt, with NED state read-out.

    Args:
        model: model directory name under ``MODELS_ROOT/aircraft``.
        site: origin of the NED frame.
        wind: steady wind (and turbulence) applied through JSBSim's atmosphere.
        dt_s: integration step, s.
        turbulence_seed: seed of JSBSim's turbulence generator (from the run's SeedSequence).
    """

    def __init__(
        self, model: str, site: Site, wind: Wind, dt_s: float, turbulence_seed: int = 0
    ) -> None:
        if not (MODELS_ROOT / "aircraft" / model / f"{model}.xml").is_file():
            raise AircraftError(f"aircraft model {model!r} not found under {MODELS_ROOT}")
        self.site = site
        self.wind = wind
        self.dt_s = float(dt_s)
        os.environ.setdefault("JSBSIM_DEBUG", "0")
        self.fdm = jsbsim.FGFDMExec(str(MODELS_ROOT), None)
        self.fdm.set_debug_level(0)
        self.fdm.disable_output()
        if not self.fdm.load_model(model):
            raise AircraftError(f"JSBSim could not load model {model!r}")
        self.fdm.set_dt(self.dt_s)
        self._turbulence_seed = int(turbulence_seed)
        self._m_north, self._m_east = site.metres_per_rad
        self._get = self.fdm.get_property_value
        self._set = self.fdm.set_property_value

    def initialise(self, p_ned: np.ndarray, v_ned: np.ndarray, yaw_rad: float) -> None:
        """Set JSBSim's initial conditions from NED and run them (also applies the wind)."""
        lat, lon, alt = self.site.ned_to_geodetic(np.asarray(p_ned, dtype=float))
        fdm = self.fdm
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = alt * FEET_PER_METRE
        fdm["ic/psi-true-deg"] = float(np.degrees(yaw_rad))
        fdm["ic/theta-deg"] = 0.0
        fdm["ic/phi-deg"] = 0.0
        fdm["ic/vn-fps"] = float(v_ned[0]) * FEET_PER_METRE
        fdm["ic/ve-fps"] = float(v_ned[1]) * FEET_PER_METRE
        fdm["ic/vd-fps"] = float(v_ned[2]) * FEET_PER_METRE
        fdm["ic/p-rad_sec"] = 0.0
        fdm["ic/q-rad_sec"] = 0.0
        fdm["ic/r-rad_sec"] = 0.0
        self.apply_wind()
        if not fdm.run_ic():
            raise AircraftError("JSBSim rejected the initial conditions")

    def apply_wind(self) -> None:
        """Write the card's wind into JSBSim's atmosphere (NED, feet per second)."""
        w = self.wind.v_ned * FEET_PER_METRE
        self._set("atmosphere/wind-north-fps", float(w[0]))
        self._set("atmosphere/wind-east-fps", float(w[1]))
        self._set("atmosphere/wind-down-fps", float(w[2]))
        if self.wind.turbulence_mps > 0.0:
            # Milspec (Dryden) turbulence, severity scaled from the rms gust.
            self._set("atmosphere/turb-type", 3)
            self._set(
                "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
                self.wind.speed_mps * FEET_PER_METRE,
            )
            severity = min(7.0, max(1.0, self.wind.turbulence_mps / 0.5))
            self._set("atmosphere/turbulence/milspec/severity", severity)
        else:
            self._set("atmosphere/turb-type", 0)

    def run(self) -> None:
        """Advance one dt_s."""
        if not self.fdm.run():
            raise AircraftError("JSBSim stopped (run() returned False)")

    def state(self) -> AircraftState:
        """Truth state in the site's NED frame."""
        g = self._get
        v = [g(name) for name in _STATE_PROPERTIES]
        p_ned = np.array([
            np.radians(v[0] - self.site.lat_deg) * self._m_north,
            np.radians(v[1] - self.site.lon_deg) * self._m_east,
            self.site.alt_m - v[2] * _FT,
        ])
        return AircraftState(
            time_s=float(g("simulation/sim-time-sec")),
            p_ned=p_ned,
            v_ned=np.array(v[3:6]) * _FT,
            euler_rad=np.array(v[6:9]),
            omega_body=np.array(v[9:12]),
        )
