"""Ownship autopilots: the protocol, the embedded model, ArduPilot SITL."""

import visafe_sim_compiled  # noqa: F401  (first: the compiled build's import hook, README)
