"""Airframes flown by JSBSim: the intruders (multirotor, VTOL quadplane) and the ownship hexarotor.

Public API: :func:`load`, :func:`dimensions`, :data:`PLATFORMS`, and the types below.
``aircraft`` imports no other project package.
"""

import visafe_sim_compiled  # noqa: F401  (first: the compiled build's import hook, README)
from aircraft.base import AircraftError, Airframe, CommandResult, VelocityControlled
from aircraft.geodesy import Site
from aircraft.registry import PLATFORMS, dimensions, load
from aircraft.state import AircraftState, AirframeDimensions
from aircraft.wind import CALM, Wind

__all__ = [
    "CALM",
    "PLATFORMS",
    "AircraftError",
    "AircraftState",
    "Airframe",
    "AirframeDimensions",
    "CommandResult",
    "Site",
    "VelocityControlled",
    "Wind",
    "dimensions",
    "load",
]
