"""Campaigns: many seeded runs of many cards.

Batch runs, the results store, the paper's tables and the HTML report.
Imports ``encounters.core`` only.
"""
