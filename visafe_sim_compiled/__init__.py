"""The compiled build: the hot modules compiled with mypyc, used only while they match their source.

``./setup.sh`` compiles :data:`MODULES` (``python3 -m visafe_sim_compiled.build``) into
``.compiled/lib/`` at the repository root, outside the source tree, and records the SHA-256 of
every compiled module's source in ``.compiled/manifest.json``. Importing this package (the first
import of ``aircraft``, ``sitl``, ``visafe`` and ``encounters`` does) decides once per process:

- ``VISAFE_PURE_PYTHON=1`` in the environment: pure Python, no hook installed;
- no build (no manifest, never built or no compiler): pure Python, silently;
- a build whose manifest matches this interpreter, the module list and every compiled module's
  source, with all its extension files present: a meta-path finder placed first on
  ``sys.meta_path`` loads those modules (and mypyc's shared library) from ``.compiled/lib/``;
- anything else (a source edited since the build, the list changed, another Python): pure
  Python for ALL modules, with one warning line on stderr naming the first stale file. The
  compiled modules call each other natively, so a partial fallback would be unsafe.

A compiled module's ``__file__`` names its extension file in ``.compiled/lib/``, so the compiled
modules find their package's data through the (pure) package, never through ``__file__``.
Results are the same either way, bit for bit (tests/integration/test_compiled_build.py).
:func:`status` says which path this process runs (``visafe-sim --version`` prints it).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import sysconfig
from collections.abc import Iterable, Mapping, MutableMapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TextIO

MODULES = (
    "encounters.core.loop",
    "encounters.core.metrics",
    "encounters.core.intruder_tape",
    "aircraft.jsbsim_base",
    "aircraft.multirotor",
    "aircraft.multirotor_control",
    "aircraft.vtol",
    "sitl.embedded",
    "sitl.lockstep.json_protocol",
    "sitl.lockstep.physics",
    "visafe.control.nominal",
    "visafe.control.setpoint",
    "visafe.control.safety_filter",
    "visafe.control.cbf",
    "visafe.control.backup_cbf",
)
"""The modules compiled with mypyc, dotted names (adding one is adding its line here)."""

ROOT = Path(__file__).resolve().parent.parent
"""Repository root: the compiled modules' sources are ``ROOT/<dotted/name>.py``."""
BUILD_DIR = ROOT / ".compiled"
"""Build artefacts (gitignored): ``lib/`` (importable extension files), ``manifest.json``."""
LIB_DIR = BUILD_DIR / "lib"
MANIFEST = BUILD_DIR / "manifest.json"
PURE_ENV = "VISAFE_PURE_PYTHON"
"""Environment variable: ``1`` forces pure Python whatever is built."""
MANIFEST_FORMAT = "visafe-compiled/1"
WARNED_ENV = "VISAFE_COMPILED_WARNED"
"""Set once a process has warned of a stale build: its children do not warn again."""


def source_path(module: str, root: Path = ROOT) -> Path:
    """The source file of a compiled module (always a plain module, never a package)."""
    return root.joinpath(*module.split(".")).with_suffix(".py")


def source_sha256(module: str, root: Path = ROOT) -> str:
    """SHA-256 (hex) of a compiled module's source bytes."""
    return hashlib.sha256(source_path(module, root).read_bytes()).hexdigest()


def interpreter_tag() -> str:
    """The extension ABI of this interpreter (e.g. ``.cpython-311-x86_64-linux-gnu.so``)."""
    return str(sysconfig.get_config_var("EXT_SUFFIX"))


@dataclass(frozen=True)
class BuildStatus:
    """Which path this process runs and why.

    Attributes:
        compiled: True when the compiled modules are loaded from the build.
        reason: one line: what was found (``compiled (11 modules, mypyc 2.4.1)``, ``pure Python:
            VISAFE_PURE_PYTHON=1``, ``pure Python: no compiled build``, ``pure Python: stale
            ...``).
    """

    compiled: bool
    reason: str


def check_build(modules: tuple[str, ...] = MODULES, root: Path = ROOT,
                environ: Mapping[str, str] = os.environ) -> tuple[BuildStatus, dict[str, Path]]:
    """Judge the build under ``root`` against the sources: (status, dotted name -> extension file).

    The mapping is empty unless the status is compiled. Reads files only; installs nothing.
    """
    if environ.get(PURE_ENV, "") not in ("", "0"):
        return BuildStatus(False, f"pure Python: {PURE_ENV}={environ[PURE_ENV]}"), {}
    manifest_path, lib_dir = root / MANIFEST.relative_to(ROOT), root / LIB_DIR.relative_to(ROOT)
    if not manifest_path.is_file():
        return BuildStatus(False, "pure Python: no compiled build (./setup.sh builds it)"), {}

    def stale(why: str) -> tuple[BuildStatus, dict[str, Path]]:
        return BuildStatus(False, f"pure Python: stale compiled build ({why})"), {}

    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        fmt, tag = manifest["format"], manifest["ext_suffix"]
        built: dict[str, dict[str, str]] = manifest["modules"]
        shared: dict[str, str] = manifest["shared"]
        mypy_version = manifest["mypy"]
        files = {m: lib_dir / built[m]["file"] for m in built}
        hashes = {m: built[m]["sha256"] for m in built}
        files.update({name: lib_dir / file for name, file in shared.items()})
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return stale(f"{manifest_path.relative_to(root)} unreadable: {exc!r}")
    if fmt != MANIFEST_FORMAT or tag != interpreter_tag():
        return stale(f"built for {tag}, this Python is {interpreter_tag()}")
    if set(built) != set(modules):
        return stale(f"the module list changed: {', '.join(sorted(set(built) ^ set(modules)))}")
    for module in modules:
        try:
            same = source_sha256(module, root) == hashes[module]
        except OSError:
            same = False
        if not same:
            return stale(f"{source_path(module, root).relative_to(root)} changed since it was built")
    missing = sorted(str(p.relative_to(root)) for p in files.values() if not p.is_file())
    if missing:
        return stale(f"{missing[0]} missing")
    return BuildStatus(True, f"compiled build: {len(modules)} modules, mypyc {mypy_version}"), files


class CompiledFinder(importlib.abc.MetaPathFinder):
    """Finds the compiled modules (and mypyc's shared library) in the build, nothing else."""

    def __init__(self, files: dict[str, Path]) -> None:
        self.files = dict(files)

    def find_spec(self, fullname: str, path: object = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        """Spec of an extension file of the build, or None for every other module."""
        file = self.files.get(fullname)
        if file is None:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(file))
        return importlib.util.spec_from_file_location(fullname, file, loader=loader)


def activate(checked: tuple[BuildStatus, dict[str, Path]], modules: tuple[str, ...] = MODULES,
             meta_path: list[object] | None = None, loaded: Iterable[str] = sys.modules,
             stderr: TextIO | None = None,
             environ: MutableMapping[str, str] = os.environ) -> BuildStatus:
    """Act on :func:`check_build`'s answer: when compiled, put the finder first on ``meta_path``.

    A stale build writes its one warning line to ``stderr`` once per process tree: it sets
    :data:`WARNED_ENV` in ``environ``, which the process's children inherit and which keeps them
    silent (a batch's workers, the CLI run by a test, whose one-line errors stay one line). A
    compiled module already imported as pure Python (the hook came too late) keeps the whole
    process pure.
    """
    status, files = checked
    if files:
        early = sorted(set(modules) & set(loaded))
        if early:
            return BuildStatus(False, f"pure Python: {early[0]} was imported before the compiled "
                                      f"build's hook")
        (sys.meta_path if meta_path is None else meta_path).insert(0, CompiledFinder(files))
    elif status.reason.startswith("pure Python: stale") and not environ.get(WARNED_ENV):
        line = f"visafe-sim: warning: {status.reason}; rerun ./setup.sh to rebuild it\n"
        (sys.stderr if stderr is None else stderr).write(line)
        environ[WARNED_ENV] = "1"
    return status


_STATUS = activate(check_build())


def status() -> BuildStatus:
    """Which path this process runs (decided once, at the first import of this package)."""
    return _STATUS


def is_compiled(module: ModuleType) -> bool:
    """True when ``module`` was loaded from the compiled build (an extension file)."""
    return isinstance(getattr(module, "__loader__", None), importlib.machinery.ExtensionFileLoader)
