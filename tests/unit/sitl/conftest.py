"""Shared by the SITL unit tests: the fake binary's interpreter and its default parameter files.

The fake SITL binary (fake_sitl_bin.py) runs through its ``#!/usr/bin/env python3`` line. So that
it runs on the interpreter of the suite (with pymavlink), not whichever python3 comes
first on PATH, the interpreter's own folder is put first on PATH for these tests: the suite
then passes the same way with the virtual environment activated or called as .venv/bin/python.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _suite_python_first_on_path(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    bin_dir = str(Path(sys.executable).parent)
    monkeypatch.setenv("PATH", bin_dir + os.pathsep + os.environ.get("PATH", ""))
    yield


@pytest.fixture()
def params_dir(tmp_path: Path) -> Path:
    """A folder with the copter and hexa default parameter files the SITL process expects."""
    d = tmp_path / "default_params"
    d.mkdir()
    (d / "copter.parm").write_text("FRAME_CLASS 1\n")
    (d / "copter-hexa.parm").write_text("FRAME_CLASS 2\n")
    return d
