"""Flight-test work: field cards, rehearsal, CI checks and their verdicts.

Imports ``encounters.core`` and ``encounters.campaign``.
"""
