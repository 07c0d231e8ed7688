"""Shared test configuration."""

from __future__ import annotations

from pathlib import Path

import pytest

REFERENCE_DIR = Path(__file__).resolve().parent / "data" / "arducopter-sitl-guided"


@pytest.fixture(scope="session")
def arducopter_reference_dir() -> Path:
    """ArduCopter SITL GUIDED-mode reference responses (copied from shared/reference)."""
    return REFERENCE_DIR
