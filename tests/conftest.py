"""Shared test configuration."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# Hypothesis: CI is repeatable (derandomised: the same examples every run, no example database),
# local runs keep exploring with fresh random examples. HYPOTHESIS_PROFILE picks one by name.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))

REFERENCE_DIR = Path(__file__).resolve().parent / "data" / "arducopter-sitl-guided"


@pytest.fixture(scope="session")
def arducopter_reference_dir() -> Path:
    """ArduCopter SITL GUIDED-mode reference responses (copied from shared/reference)."""
    return REFERENCE_DIR
