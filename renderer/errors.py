"""The renderer's exception."""

from __future__ import annotations


class RendererError(ValueError):
    """Bad renderer input (unknown preset, camera id, platform, ...) or a rendering failure.

    The message names the offending key and the allowed values.
    """
