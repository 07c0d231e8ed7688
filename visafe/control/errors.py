"""The control package's exception."""

from __future__ import annotations


class ControlError(ValueError):
    """Bad controller input or configuration; the message names the key and the allowed values."""
