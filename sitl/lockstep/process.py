"""ArduCopter SITL with the JSON physics backend, isolated as :mod:`sitl.ardupilot.process` does.

:class:`LockstepSitlProcess` is a :class:`sitl.ardupilot.process.SitlProcess` started with
``--model JSON:127.0.0.1`` instead of the built-in hexa physics. Its physics socket must be
served from the moment the binary runs (SITL's start-up already waits on physics frames), so
``on_spawn(pid)`` is called right after the process exists and before the wait for its
MAVLink port: the caller binds the physics socket there (in SITL's private network namespace,
see :func:`sitl.lockstep.physics.open_physics_socket`) and starts answering frames.

Listening sockets: in the "netns" isolation SITL and the physics socket share a namespace
holding only a loopback interface, so neither can be reached from outside it. In "loopback"
isolation the physics socket binds 127.0.0.1, while SITL's own JSON socket is auto-bound to
0.0.0.0:<ephemeral> by its first ``sendto`` (and RC input to 0.0.0.0:5501 + 10 * I, as with
the built-in physics): :meth:`SitlProcess.exposed_sockets` reports both.
"""

from __future__ import annotations

from collections.abc import Callable

from sitl.ardupilot.process import SitlConfig, SitlProcess

JSON_MODEL = "JSON:127.0.0.1"
"""SITL's ``--model`` for the JSON backend with the physics on (SITL's own) loopback."""
START_TIME_UTC = 1_735_689_600
"""SITL's ``--start-time`` (UNIX time, s: 2025-01-01T00:00:00Z). Without it SITL takes the
system clock's second at boot as the UTC of its simulated GPS (time of week, date): an input
from the wall clock, different in every run."""


class LockstepSitlProcess(SitlProcess):
    """ArduCopter SITL flying the project's JSON physics.

    Args:
        config: as for SitlProcess (``speedup`` 1: the physics sets the pace; see
            :class:`sitl.lockstep.ownship.LockstepOwnshipConfig`).
        on_spawn: called with the binary's pid as soon as it runs (before the ready wait).
    """

    def __init__(self, config: SitlConfig, on_spawn: Callable[[int], None]) -> None:
        super().__init__(config)
        self._on_spawn = on_spawn

    def command(self, serial0: str) -> list[str]:
        """The SitlProcess command line with ``--model JSON:127.0.0.1`` and a fixed start time."""
        cmd = super().command(serial0)
        cmd[cmd.index("--model") + 1] = JSON_MODEL
        return [*cmd, "--start-time", str(START_TIME_UTC)]

    def spawned(self, pid: int) -> None:
        """Serve the physics socket from the moment the binary runs (see the module docstring)."""
        self._on_spawn(pid)
