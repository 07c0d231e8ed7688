"""The install lock: complete, consistent with pyproject.toml and constraints.txt, and in use."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements-lock.txt"


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or line.startswith("-"):
            continue
        name, sep, version = line.partition("==")
        assert sep, f"{path.name}: not an exact pin: {line!r}"
        pins[_canonical(name)] = version.strip()
    return pins


def _requirement_name(spec: str) -> str:
    return _canonical(re.match(r"[A-Za-z0-9_.-]+", spec).group(0))


def test_lock_pins_every_declared_dependency() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        declared += extra
    pins = _pins(LOCK)
    missing = sorted({_requirement_name(s) for s in declared} - set(pins))
    assert not missing, f"requirements-lock.txt lacks {missing}: remake it (see setup.sh)"


def test_lock_keeps_the_torch_cpu_pin() -> None:
    torch_pin = _pins(ROOT / "constraints.txt")["torch"]
    assert _pins(LOCK)["torch"].split("+")[0] == torch_pin


def test_installed_packages_are_the_locked_versions() -> None:
    # setup.sh installs from the lock; an environment that drifted from it is not the one CI passed.
    drifted = []
    for name, version in _pins(LOCK).items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            if name == "ray":  # the optional engine: installed by setup.sh --test only
                continue
            drifted.append(f"{name} (locked {version}, not installed)")
            continue
        if installed != version:
            drifted.append(f"{name} (locked {version}, installed {installed})")
    if drifted:
        pytest.fail("environment differs from requirements-lock.txt: " + ", ".join(drifted))
