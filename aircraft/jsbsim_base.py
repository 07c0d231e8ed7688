"""One JSBSim instance per aircraft, loaded from the models shipped inside this package.

Owns the conversions between JSBSim's properties (feet, geodetic) and the site's NED frame.
Airframe classes build on it and add their flight control.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

import jsbsim
import numpy as np

from aircraft.base import AircraftError
from aircraft.geodesy import FEET_PER_METRE, Site
from aircraft.state import AircraftState
from aircraft.wind import Wind

MODELS_ROOT = Path(str(importlib.resources.files("aircraft"))).resolve() / "models"
"""JSBSim root directory: ``aircraft/<model>/<model>.xml``, ``engine/``, ``systems/``."""

_FT = 0.3048

STATE_PROPERTIES = (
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
"""The properties :meth:`JSBSimAircraft.read_state_floats` reads, in its order."""


def jsbsim_package_root() -> Path:
    """Root directory of the installed jsbsim package's own aircraft, engine and systems files."""
    return Path(jsbsim.get_default_root_dir())


class JSBSimAircraft:
    """A JSBSim FDM of one model, stepped at a fixed dt, with NED state read-out.

    Args:
        model: model directory name under ``MODELS_ROOT/aircraft``.
        site: origin of the NED frame.
        wind: steady wind (and turbulence) applied through JSBSim's atmosphere.
        dt_s: integration step, s.
        turbulence_seed: seed of JSBSim's turbulence generator (from the run's SeedSequence).
        root: JSBSim root directory holding ``aircraft/<model>``, ``engine/``, ``systems/``
            (default :data:`MODELS_ROOT`, the models shipped here; :func:`jsbsim_package_root`
            for the aircraft library of the installed jsbsim package).
    """

    def __init__(
        self, model: str, site: Site, wind: Wind, dt_s: float, turbulence_seed: int = 0,
        root: Path | None = None,
    ) -> None:
        root = MODELS_ROOT if root is None else Path(root)
        if not (root / "aircraft" / model / f"{model}.xml").is_file():
            raise AircraftError(f"aircraft model {model!r} not found under {root}")
        self.site = site
        self.wind = wind
        self.dt_s = float(dt_s)
        os.environ.setdefault("JSBSIM_DEBUG", "0")
        self.fdm = jsbsim.FGFDMExec(str(root), None)
        self.fdm.set_debug_level(0)
        self.fdm.disable_output()
        if not self.fdm.load_model(model):
            raise AircraftError(f"JSBSim could not load model {model!r}")
        self.fdm.set_dt(self.dt_s)
        self._turbulence_seed = int(turbulence_seed)
        self._initialised_once = False
        self._m_north, self._m_east = site.metres_per_rad
        self._get = self.fdm.get_property_value
        self._set = self.fdm.set_property_value
        self._pm = self.fdm.get_property_manager()
        self._state_getters = tuple(self.node(name).get_double_value for name in STATE_PROPERTIES)
        self._time_getter = self.node("simulation/sim-time-sec").get_double_value
        self._lat0 = float(site.lat_deg)
        self._lon0 = float(site.lon_deg)
        self._alt0 = float(site.alt_m)
        self._k_north = np.pi / 180.0 * self._m_north
        self._k_east = np.pi / 180.0 * self._m_east

    def node(self, name: str) -> jsbsim.FGPropertyNode:
        """Return the JSBSim property node ``name`` (its get/set_double_value cost ~0.1 us).

        Raises:
            AircraftError: the model has no such property.
        """
        node = self._pm.get_node(name, False)
        if node is None:
            raise AircraftError(f"JSBSim property {name!r} not found in this model")
        return node

    def read_state_floats(self) -> tuple[float, ...]:
        """Fast state read-out as plain floats, for per-step control.

        Returns:
            (p_n, p_e, p_d) m, (v_n, v_e, v_d) m/s in the site's NED frame, (roll, pitch, yaw)
            rad, (p, q, r) body FRD rad/s: a 12-tuple.
        """
        lat, lon, h, vn, ve, vd, phi, theta, psi, p, q, r = [g() for g in self._state_getters]
        return (
            (lat - self._lat0) * self._k_north,
            (lon - self._lon0) * self._k_east,
            self._alt0 - h * _FT,
            vn * _FT,
            ve * _FT,
            vd * _FT,
            phi,
            theta,
            psi,
            p,
            q,
            r,
        )

    @property
    def time_s(self) -> float:
        """JSBSim simulation time, s."""
        return self._time_getter()

    def initialise(
        self,
        p_ned: np.ndarray,
        v_ned: np.ndarray,
        yaw_rad: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        settle_fcs_steps: int = 0,
    ) -> None:
        """Set JSBSim's initial conditions from NED and run them, then apply the card's wind.

        Args:
            p_ned: (3,) position, m, site NED.
            v_ned: (3,) ground velocity, m/s, NED.
            yaw_rad: initial heading (ZYX Euler yaw), rad.
            roll_rad: initial roll, rad (a trimmed multirotor leans into its drag).
            pitch_rad: initial pitch, rad.
            settle_fcs_steps: after the initial conditions, run the FCS this many steps with
                integration suspended (the aircraft does not move; lag filters such as rotor
                spin-up reach their inputs), then re-run the initial conditions so that the
                integrators start clean at sim time 0.
        """
        lat, lon, alt = self.site.ned_to_geodetic(np.asarray(p_ned, dtype=float))
        fdm = self.fdm
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = alt * FEET_PER_METRE
        # the ground is at the site's altitude (heights above ground drive the turbulence)
        fdm["ic/terrain-elevation-ft"] = self.site.alt_m * FEET_PER_METRE
        fdm["ic/psi-true-deg"] = float(np.degrees(yaw_rad))
        fdm["ic/theta-deg"] = float(np.degrees(pitch_rad))
        fdm["ic/phi-deg"] = float(np.degrees(roll_rad))
        fdm["ic/vn-fps"] = float(v_ned[0]) * FEET_PER_METRE
        fdm["ic/ve-fps"] = float(v_ned[1]) * FEET_PER_METRE
        fdm["ic/vd-fps"] = float(v_ned[2]) * FEET_PER_METRE
        fdm["ic/p-rad_sec"] = 0.0
        fdm["ic/q-rad_sec"] = 0.0
        fdm["ic/r-rad_sec"] = 0.0
        # the IC's own wind is derived from its velocity conversions (rounding, ~1e-14 fps,
        # depending on the previous IC): pin it to zero so a re-used instance starts exactly
        # like a fresh one; the card's wind is applied after run_ic (apply_wind)
        fdm["ic/vw-mag-fps"] = 0.0
        fdm["ic/vn-fps"] = float(v_ned[0]) * FEET_PER_METRE
        fdm["ic/ve-fps"] = float(v_ned[1]) * FEET_PER_METRE
        fdm["ic/vd-fps"] = float(v_ned[2]) * FEET_PER_METRE
        self._set("simulation/randomseed", self._turbulence_seed)
        self._initialised_once = True
        if not fdm.run_ic():
            raise AircraftError("JSBSim rejected the initial conditions")
        if settle_fcs_steps > 0:
            fdm.suspend_integration()
            for _ in range(int(settle_fcs_steps)):
                fdm.run()
            fdm.resume_integration()
            if not fdm.run_ic():
                raise AircraftError("JSBSim rejected the initial conditions")
            fdm.set_sim_time(0.0)
        # after run_ic: JSBSim's run_ic overwrites the atmosphere's wind with the (zero) wind
        # of the initial conditions
        self.apply_wind()

    def reset_models(self) -> None:
        """Clear every JSBSim model state, so that a re-used instance flies like a fresh one.

        JSBSim's reset_to_initial_conditions: FCS filters and integrators, integrator history,
        system-file properties back to their declared values, and the atmosphere's wind (call
        :meth:`initialise`, which applies the wind, afterwards). No-op before the first
        :meth:`initialise`. Same card + same seed = the same run, bit for bit.
        """
        if self._initialised_once:
            self.fdm.reset_to_initial_conditions(0)

    def apply_wind(self) -> None:
        """Write the card's wind into JSBSim's atmosphere (NED, feet per second)."""
        w = self.wind.v_ned * FEET_PER_METRE
        self._set("atmosphere/wind-north-fps", float(w[0]))
        self._set("atmosphere/wind-east-fps", float(w[1]))
        self._set("atmosphere/wind-down-fps", float(w[2]))
        if self.wind.turbulence_mps > 0.0:
            # MIL-F-8785C (Dryden) turbulence. Below 1000 ft AGL its intensity follows the wind
            # at 20 ft: sigma_w = 0.1 W20 (vertical), horizontal sigma_u,v = sigma_w /
            # (0.177 + 0.000823 h_ft)^0.4, about 1.4-1.6 sigma_w at 50-150 m. W20 is set so
            # that the vertical rms gust equals turbulence_mps (the horizontal is larger, as
            # in the standard); the severity (used above 2000 ft) from the same figure.
            self._set("atmosphere/turb-type", 3)
            self._set(
                "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
                10.0 * self.wind.turbulence_mps * FEET_PER_METRE,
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
        v = self.read_state_floats()
        return AircraftState(
            time_s=self._time_getter(),
            p_ned=np.array(v[0:3]),
            v_ned=np.array(v[3:6]),
            euler_rad=np.array(v[6:9]),
            omega_body=np.array(v[9:12]),
        )
