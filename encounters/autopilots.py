"""Which autopilot flies the ownship: the embedded model (default) or ArduPilot SITL.

``embedded`` needs nothing installed. ``ardupilot`` starts the ArduCopter SITL binary named by
``--sitl-bin`` or ``$VISAFE_ARDUCOPTER`` (hexa frame, ArduPilot's default copter + hexa
parameters, MAVLink on loopback only) and flies it through DroneKit; the autopilot's clock
drives the loop's ticks (see :mod:`sitl.ardupilot.ownship`).
"""

from __future__ import annotations

from pathlib import Path

from encounters.cards import Card
from encounters.errors import VisafeSimError
from encounters.seeding import RunSeeds
from encounters.simulation import OwnshipFactory, embedded_ownship, site_of
from sitl.ownship import Ownship

AUTOPILOTS = ("embedded", "ardupilot")


def ownship_factory(autopilot: str, sitl_bin: Path | None = None, sitl_params: Path | None = None,
                    speedup: float = 10.0, instance: int = 0) -> OwnshipFactory:
    """A factory of the chosen autopilot's ownship; checks the SITL binary before any run."""
    if autopilot == "embedded":
        return embedded_ownship
    if autopilot != "ardupilot":
        raise VisafeSimError(f"--autopilot {autopilot}: allowed: {', '.join(AUTOPILOTS)}")
    from sitl.ardupilot import ArduPilotOwnship, ArduPilotOwnshipConfig, SitlConfigError
    from sitl.ardupilot.process import find_default_params, resolve_binary

    if not 0.1 <= speedup <= 100.0:
        raise VisafeSimError(f"--speedup {speedup}: allowed [0.1, 100]")
    if not 0 <= instance <= 50:
        raise VisafeSimError(f"--instance {instance}: allowed 0-50")
    try:
        binary = resolve_binary(sitl_bin)
        find_default_params(binary, sitl_params)
    except SitlConfigError as exc:
        raise VisafeSimError(str(exc)) from None

    def make(card: Card, seeds: RunSeeds) -> Ownship:
        del seeds  # SITL's own noise is the autopilot's
        return ArduPilotOwnship(ArduPilotOwnshipConfig(
            site=site_of(card), binary=binary, params_dir=sitl_params,
            instance=instance, speedup=speedup))

    return make
