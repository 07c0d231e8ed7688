"""ArduPilot SITL ownship: the SITL process, the DroneKit adapter and the Ownship on top."""

from sitl.ardupilot.adapter import AdapterTimeouts, AutopilotSample, DroneKitAdapter
from sitl.ardupilot.ownship import ArduPilotOwnship, ArduPilotOwnshipConfig
from sitl.ardupilot.process import (
    SitlConfig,
    SitlConfigError,
    SitlHome,
    SitlProcess,
    SitlProcessError,
    exposed_sockets,
    find_default_params,
    list_sockets,
    resolve_binary,
)

__all__ = [
    "AdapterTimeouts",
    "ArduPilotOwnship",
    "ArduPilotOwnshipConfig",
    "AutopilotSample",
    "DroneKitAdapter",
    "SitlConfig",
    "SitlConfigError",
    "SitlHome",
    "SitlProcess",
    "SitlProcessError",
    "exposed_sockets",
    "find_default_params",
    "list_sockets",
    "resolve_binary",
]
