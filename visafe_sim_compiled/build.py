"""Build the compiled modules with mypyc: ``python3 -m visafe_sim_compiled.build`` (setup.sh runs it).

Prints one line and exits 0 when the build is up to date (the manifest matches every source,
this interpreter and the installed mypyc), when it was built, or when it cannot be built here
(no C compiler, no Python headers, no mypyc: the pure-Python path runs). A failed compile (e.g. a
type error mypyc refuses in a compiled module) prints one line naming its log and exits 0 too,
leaving no manifest: the install goes on and the pure path runs; under CI the compiled-build
test (tests/integration/test_compiled_build.py) then fails, so the failure is not missed. The
manifest is written last: a build cut off half-way is never taken for a valid one.
``VISAFE_PURE_PYTHON=1`` skips the build. ``--force`` rebuilds even when up to date.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import visafe_sim_compiled as vc

GROUP = "visafe_sim_native"
"""mypyc group name: the shared library is ``visafe_sim_native__mypyc<EXT_SUFFIX>``."""
MYPY_CONFIG = Path(__file__).with_name("mypyc.ini")
"""mypy options of the compile: the project's modules followed, third-party packages skipped."""
LOG = vc.BUILD_DIR / "build.log"


def _say(line: str) -> None:
    print(f"setup.sh: compiled build: {line}", flush=True)


def missing_tool() -> str | None:
    """What the build lacks on this machine (one phrase), or None when it can be built."""
    try:
        import mypyc  # noqa: F401
    except ImportError:
        return "mypyc not installed (pip install -e '.[compile]')"
    cc = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc} not found)"
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        return f"no Python headers ({include / 'Python.h'} not found)"
    return None


def mypy_version() -> str:
    """Version of the installed mypy (mypyc ships with it)."""
    from mypy.version import __version__

    return str(__version__)


def up_to_date() -> bool:
    """True when the recorded build matches the sources, this Python and this mypyc."""
    status, _files = vc.check_build()
    if not status.compiled:
        return False
    manifest = json.loads(vc.MANIFEST.read_text(encoding="utf-8"))
    return bool(manifest["mypy"] == mypy_version())


def _compile(out_lib: Path, work: Path) -> dict[str, object]:
    """Compile :data:`MODULES` into ``out_lib``; return the manifest (not yet written).

    Runs in the child process whose output goes to the log. Hashes are taken before the compile,
    so a source edited during the build makes the manifest stale, never wrongly valid.
    """
    from mypyc.build import mypycify
    from setuptools import Distribution

    os.chdir(vc.ROOT)
    hashes = {m: vc.source_sha256(m) for m in vc.MODULES}
    paths = [str(vc.source_path(m).relative_to(vc.ROOT)) for m in vc.MODULES]
    flags = ["--config-file", str(MYPY_CONFIG), "--cache-dir", str(vc.BUILD_DIR / "mypy_cache")]
    extensions = mypycify([*flags, *paths], opt_level="3", group_name=GROUP,
                          target_dir=str(work / "c"))
    dist = Distribution({"name": "visafe-sim-compiled", "ext_modules": extensions})
    dist.script_name = "visafe_sim_compiled.build"
    cmd = dist.get_command_obj("build_ext")
    cmd.build_lib = str(out_lib)  # type: ignore[attr-defined]
    cmd.build_temp = str(work / "temp")  # type: ignore[attr-defined]
    dist.run_command("build_ext")
    suffix = vc.interpreter_tag()
    modules = {}
    for m in vc.MODULES:
        file = Path(*m.split(".")).with_suffix("")
        file = file.with_name(file.name + suffix)
        if not (out_lib / file).is_file():
            raise RuntimeError(f"mypyc produced no {file}")
        modules[m] = {"sha256": hashes[m], "file": str(file)}
    shared = {f"{GROUP}__mypyc": f"{GROUP}__mypyc{suffix}"}
    for name, file in shared.items():
        if not (out_lib / file).is_file():
            raise RuntimeError(f"mypyc produced no shared library {file} ({name})")
    return {"format": vc.MANIFEST_FORMAT, "mypy": mypy_version(), "ext_suffix": suffix,
            "python": sys.version.split()[0], "modules": modules, "shared": shared}


def build(force: bool = False) -> int:
    """The build step: up-to-date check, compile in a child process, swap in, manifest last."""
    if os.environ.get(vc.PURE_ENV, "") not in ("", "0"):
        _say(f"skipped ({vc.PURE_ENV}={os.environ[vc.PURE_ENV]}): the pure-Python path runs")
        return 0
    lack = missing_tool()
    if lack is not None:
        valid = vc.check_build(environ={})[0].compiled
        _say(f"not built: {lack}: " + ("the existing build, still matching its sources, stays in use"
                                       if valid else "the pure-Python path runs"))
        return 0
    if not force and up_to_date():
        _say(f"up to date ({len(vc.MODULES)} modules, mypyc {mypy_version()}), not rebuilt")
        return 0
    vc.BUILD_DIR.mkdir(exist_ok=True)
    vc.MANIFEST.unlink(missing_ok=True)
    new_lib, work = vc.BUILD_DIR / "lib.new", vc.BUILD_DIR / "work"
    for d in (new_lib, work):
        shutil.rmtree(d, ignore_errors=True)
    start = time.monotonic()
    with LOG.open("w", encoding="utf-8") as log:
        proc = subprocess.run([sys.executable, "-m", "visafe_sim_compiled.build", "--child",
                               str(new_lib), str(work)], stdout=log, stderr=subprocess.STDOUT,
                              cwd=vc.ROOT, check=False)
    took = time.monotonic() - start
    manifest_new = work / "manifest.json"
    if proc.returncode != 0 or not manifest_new.is_file():
        _say(f"FAILED after {took:.0f} s (exit {proc.returncode}; log: {LOG.relative_to(vc.ROOT)}): "
             f"the pure-Python path runs")
        return 0
    shutil.rmtree(vc.LIB_DIR, ignore_errors=True)
    new_lib.rename(vc.LIB_DIR)
    os.replace(manifest_new, vc.MANIFEST)
    shutil.rmtree(work, ignore_errors=True)
    _say(f"built {len(vc.MODULES)} modules with mypyc {mypy_version()} in {took:.0f} s "
         f"({vc.LIB_DIR.relative_to(vc.ROOT)})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point (``--child LIB WORK`` is the compile itself, run by :func:`build`)."""
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--child"]:
        out_lib, work = Path(args[1]), Path(args[2])
        manifest = _compile(out_lib, work)
        (work / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n",
                                            encoding="utf-8")
        return 0
    return build(force="--force" in args)


if __name__ == "__main__":
    sys.exit(main())
