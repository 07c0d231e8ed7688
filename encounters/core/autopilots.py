"""Which autopilot flies the ownship: the embedded model (default) or ArduPilot SITL.

``embedded`` needs nothing installed. ``ardupilot`` starts the ArduCopter SITL binary named by
``--sitl-bin`` or ``$VISAFE_ARDUCOPTER`` (hexa frame, ArduPilot's default copter + hexa
parameters, MAVLink on loopback only) and flies it through DroneKit; the autopilot's clock
drives the loop's ticks (see :mod:`sitl.ardupilot.ownship`). ``ardupilot-lockstep`` starts the
same binary with ``--model JSON:127.0.0.1``: the project's JSBSim X6 is its physics, stepped
frame by frame by the encounter loop, so SITL, intruder and perception share one clock and a
run is repeatable (see :mod:`sitl.lockstep.ownship`; ``--speedup`` does not apply: the loop
sets the pace).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from encounters.core.errors import VisafeSimError

if TYPE_CHECKING:  # the CLI imports AUTOPILOTS when it builds its parser: keep that light
    from encounters.core.cards import Card
    from encounters.core.loop import OwnshipFactory
    from encounters.core.seeding import RunSeeds
    from sitl.ownship import Ownship

AUTOPILOTS = ("embedded", "ardupilot", "ardupilot-lockstep")


def ownship_factory(autopilot: str, sitl_bin: Path | None = None, sitl_params: Path | None = None,
                    speedup: float = 10.0, instance: int = 0) -> OwnshipFactory:
    """A factory of the chosen autopilot's ownship; checks the SITL binary before any run."""
    from encounters.core.loop import embedded_ownship, site_of

    if autopilot == "embedded":
        return embedded_ownship
    if autopilot not in AUTOPILOTS:
        raise VisafeSimError(f"--autopilot {autopilot}: allowed: {', '.join(AUTOPILOTS)}")
    from sitl.ardupilot import ArduPilotOwnship, ArduPilotOwnshipConfig

    if autopilot == "ardupilot-lockstep":
        return _lockstep_factory(sitl_bin, sitl_params, instance)
    if not 0.1 <= speedup <= 100.0:
        raise VisafeSimError(f"--speedup {speedup}: allowed [0.1, 100]")
    binary = _checked_binary(sitl_bin, sitl_params, instance)

    def make(card: Card, seeds: RunSeeds) -> Ownship:
        del seeds  # SITL's own noise is the autopilot's
        return ArduPilotOwnship(ArduPilotOwnshipConfig(
            site=site_of(card), binary=binary, params_dir=sitl_params,
            instance=instance, speedup=speedup))

    return make


def _lockstep_factory(sitl_bin: Path | None, sitl_params: Path | None,
                      instance: int) -> OwnshipFactory:
    """The lockstep SITL ownship's factory (the card's wind and the run's turbulence seed)."""
    from encounters.core.loop import site_of, wind_of
    from sitl.lockstep import ArduPilotLockstepOwnship, LockstepOwnshipConfig

    binary = _checked_binary(sitl_bin, sitl_params, instance)

    def make(card: Card, seeds: RunSeeds) -> Ownship:
        return ArduPilotLockstepOwnship(LockstepOwnshipConfig(
            site=site_of(card), wind=wind_of(card), binary=binary, params_dir=sitl_params,
            instance=instance, turbulence_seed=seeds.ownship_turbulence_seed))

    return make


def _checked_binary(sitl_bin: Path | None, sitl_params: Path | None, instance: int) -> Path:
    """The SITL binary (``--sitl-bin`` or ``$VISAFE_ARDUCOPTER``), checked with its defaults."""
    from sitl.ardupilot import SitlConfigError
    from sitl.ardupilot.process import find_default_params, resolve_binary

    if not 0 <= instance <= 50:
        raise VisafeSimError(f"--instance {instance}: allowed 0-50")
    try:
        binary = resolve_binary(sitl_bin)
        find_default_params(binary, sitl_params)
    except SitlConfigError as exc:
        raise VisafeSimError(str(exc)) from None
    return binary
