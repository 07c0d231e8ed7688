"""The lockstep link's exceptions.

A module of their own: the compiled build's mypyc cannot compile classes derived from built-in
exceptions. :mod:`sitl.lockstep.physics` and :mod:`sitl.lockstep.json_protocol` import them
from here (and so still export them).
"""

from __future__ import annotations


class LockstepProtocolError(ValueError):
    """A datagram that is not a valid SITL servo packet (length or magic)."""


class LockstepError(RuntimeError):
    """The lockstep link failed (no frame in time, SITL gone, socket set-up failed)."""
