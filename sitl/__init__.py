"""Ownship autopilots: the protocol, the embedded model, ArduPilot SITL."""
