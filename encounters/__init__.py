"""The encounter and what drives it, one subpackage per job (README, Layout).

core        one encounter: cards, geometry, seeding, the multi-rate loop, perception modes,
            metrics, results, the trajectory log, outputs
campaign    batch runs, the results store, the paper's tables, the HTML report
flighttest  field cards, rehearsal, CI checks and their verdicts
training    the detector's data, training and evaluation; the surrogate's calibration
cli         the visafe-sim subcommands, one module each

Imports flow one way: core imports no other room; campaign imports core; flighttest imports
core and campaign; training imports core; cli may import all (tests/unit/test_import_directions.py).
"""

import visafe_sim_compiled  # noqa: F401  (first: the compiled build's import hook, README)
