"""The encounter core: one card in, one flown encounter out.

Cards, geometry, seeding, the multi-rate loop, perception modes, metrics, results,
the trajectory log, outputs and plots, the autopilot choice. Imports no other
subpackage of ``encounters`` (see README, Layout).
"""
