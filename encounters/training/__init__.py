"""The detector's data, training and evaluation, and the surrogate's calibration.

One module per stage. Imports ``encounters.core`` only.
"""
