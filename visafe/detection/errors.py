"""Exceptions of the detection stack."""

from __future__ import annotations


class DetectionError(ValueError):
    """Bad input to the detector (the message names the argument and what is allowed)."""
