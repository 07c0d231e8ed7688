"""The onboard ViSafe stack: detection, fusion, control. Imports no other project package."""

import visafe_sim_compiled  # noqa: F401  (first: the compiled build's import hook, README)
