"""What every training stage shares: the log callback, rates of counts, JSON records."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

Log = Callable[[str], None]


def rate(num: int, den: int) -> float | None:
    """``num / den``, or None when ``den`` is 0."""
    return None if den == 0 else num / den


def jsonable(obj: Any) -> Any:
    """``obj`` with paths as str and numpy scalars as Python numbers (for JSON)."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
