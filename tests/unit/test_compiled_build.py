"""The compiled build's guard: used only when every compiled module matches its recorded source.

Judged on a made-up tree in a temporary directory (sources, a manifest, empty extension files):
nothing is compiled or loaded here. The build itself and its identical results are
tests/integration/test_compiled_build.py.
"""

from __future__ import annotations

import ast
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import visafe_sim_compiled as vc

ROOT = Path(__file__).resolve().parents[2]
MODS = ("pkg.alpha", "pkg.sub.beta")


def _tree(tmp_path: Path, *, modules: tuple[str, ...] = MODS, suffix: str | None = None) -> Path:
    """A source tree with ``modules`` built: sources, their extension files, a valid manifest."""
    suffix = vc.interpreter_tag() if suffix is None else suffix
    built = {}
    for m in modules:
        src = vc.source_path(m, tmp_path)
        src.parent.mkdir(parents=True, exist_ok=True)
        src.write_text(f"X = {m!r}\n")
        ext = Path(*m.split(".")).with_suffix("")
        ext = ext.with_name(ext.name + suffix)
        (tmp_path / ".compiled/lib" / ext).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / ".compiled/lib" / ext).write_bytes(b"")
        built[m] = {"sha256": vc.source_sha256(m, tmp_path), "file": str(ext)}
    (tmp_path / ".compiled/lib" / f"g__mypyc{suffix}").write_bytes(b"")
    manifest = {"format": vc.MANIFEST_FORMAT, "mypy": "2.4.1", "ext_suffix": suffix,
                "python": "3.11.7", "modules": built, "shared": {"g__mypyc": f"g__mypyc{suffix}"}}
    (tmp_path / ".compiled/manifest.json").write_text(json.dumps(manifest))
    return tmp_path


def test_a_matching_build_is_used_with_every_module_and_the_shared_library(tmp_path):
    root = _tree(tmp_path)
    status, files = vc.check_build(MODS, root, {})
    assert status.compiled, status.reason
    assert status.reason == "compiled build: 2 modules, mypyc 2.4.1"
    assert set(files) == {*MODS, "g__mypyc"}
    assert all(p.is_file() and p.is_relative_to(root / ".compiled/lib") for p in files.values())


def test_an_edited_source_makes_all_modules_pure_and_names_the_file(tmp_path):
    root = _tree(tmp_path)
    vc.source_path("pkg.sub.beta", root).write_text("X = 'edited'\n")
    status, files = vc.check_build(MODS, root, {})
    assert not status.compiled and files == {}  # alpha still matches: no partial fallback
    assert status.reason == ("pure Python: stale compiled build (pkg/sub/beta.py changed since it "
                             "was built)")


@pytest.mark.parametrize("breakage, phrase", [
    ("list", "the module list changed: pkg.gamma"),
    ("python", "built for .cpython-39-x86_64-linux-gnu.so"),
    ("missing", "pkg/alpha"),
    ("deleted", "pkg/sub/beta.py changed since it was built"),
    ("garbage", "manifest.json unreadable"),
])
def test_every_kind_of_stale_build_falls_back_to_pure(tmp_path, breakage, phrase):
    modules = MODS
    if breakage == "python":
        root = _tree(tmp_path, suffix=".cpython-39-x86_64-linux-gnu.so")
    else:
        root = _tree(tmp_path)
    if breakage == "list":
        modules = (*MODS, "pkg.gamma")
    elif breakage == "missing":
        next((root / ".compiled/lib/pkg").glob("alpha*")).unlink()
    elif breakage == "deleted":
        vc.source_path("pkg.sub.beta", root).unlink()
    elif breakage == "garbage":
        (root / ".compiled/manifest.json").write_text("{not json")
    status, files = vc.check_build(modules, root, {})
    assert not status.compiled and files == {}
    assert status.reason.startswith("pure Python: stale compiled build (") and phrase in status.reason


def test_no_build_is_pure_without_a_warning(tmp_path):
    status, files = vc.check_build(MODS, tmp_path, {})
    assert (status.compiled, files) == (False, {})
    err = io.StringIO()
    meta: list[object] = []
    assert vc.activate((status, files), MODS, meta, (), err, {}) == status
    assert meta == [] and err.getvalue() == ""


@pytest.mark.parametrize("value, pure", [("1", True), ("yes", True), ("0", False), ("", False)])
def test_the_environment_variable_forces_pure_python(tmp_path, value, pure):
    status, files = vc.check_build(MODS, _tree(tmp_path), {vc.PURE_ENV: value})
    assert status.compiled is not pure and bool(files) is not pure
    if pure:
        assert status.reason == f"pure Python: VISAFE_PURE_PYTHON={value}"


def test_activate_installs_the_finder_first_or_warns_in_one_line(tmp_path):
    root = _tree(tmp_path)
    meta: list[object] = ["path finder"]
    status = vc.activate(vc.check_build(MODS, root, {}), MODS, meta, (), io.StringIO())
    assert status.compiled and isinstance(meta[0], vc.CompiledFinder) and meta[1] == "path finder"
    spec = meta[0].find_spec("pkg.alpha")
    assert spec is not None and spec.origin.endswith("alpha" + vc.interpreter_tag())
    assert meta[0].find_spec("pkg.other") is None and meta[0].find_spec("pkg") is None

    vc.source_path("pkg.alpha", root).write_text("X = 2\n")
    err, meta, environ = io.StringIO(), [], {}
    status = vc.activate(vc.check_build(MODS, root, {}), MODS, meta, (), err, environ)
    assert not status.compiled and meta == []
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and "pkg/alpha.py changed since it was built" in lines[0]
    assert lines[0].startswith("visafe-sim: warning: pure Python: stale compiled build")
    # once per process tree: a child (inheriting the environment) runs pure without a word
    assert environ == {vc.WARNED_ENV: "1"}
    err = io.StringIO()
    status = vc.activate(vc.check_build(MODS, root, environ), MODS, [], (), err, environ)
    assert not status.compiled and err.getvalue() == ""


def test_a_module_imported_before_the_hook_keeps_the_process_pure(tmp_path):
    meta: list[object] = []
    status = vc.activate(vc.check_build(MODS, _tree(tmp_path), {}), MODS, meta, ["pkg.alpha"])
    assert not status.compiled and meta == [] and "pkg.alpha was imported before" in status.reason


def test_every_listed_module_exists_and_is_a_plain_module():
    assert len(set(vc.MODULES)) == len(vc.MODULES)
    for m in vc.MODULES:
        assert vc.source_path(m).is_file(), m
        assert not (vc.source_path(m).with_suffix("") / "__init__.py").exists(), m


def test_each_package_with_a_compiled_module_imports_the_hook_first():
    # the hook must run before any compiled module is imported; each top package's __init__
    # imports it before anything of its own
    for top in sorted({m.split(".")[0] for m in vc.MODULES}):
        tree = ast.parse((ROOT / top / "__init__.py").read_text(encoding="utf-8"))
        imports = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
        assert imports, f"{top}/__init__.py imports nothing"
        first = imports[0]
        assert isinstance(first, ast.Import) and first.names[0].name == "visafe_sim_compiled", top


def test_the_guard_imports_no_project_package():
    # it decides before any of them is imported, so it may not import one itself
    project = {"aircraft", "renderer", "sitl", "visafe", "encounters"}
    for path in sorted((ROOT / "visafe_sim_compiled").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not {n.split(".")[0] for n in names} & project, f"{path.name}: {names}"


def test_version_says_which_build_runs():
    out = subprocess.run([sys.executable, "-m", "encounters.cli", "--version"], capture_output=True,
                         text=True, env={**_env(), vc.PURE_ENV: "1"}, cwd=ROOT, check=True)
    assert out.stdout.strip().endswith("(pure Python: VISAFE_PURE_PYTHON=1)"), out.stdout
    assert len(out.stdout.splitlines()) == 1  # one line, however long


def _env() -> dict[str, str]:
    """This process's environment (less a forced pure path), importing this tree."""
    env = {k: v for k, v in os.environ.items() if k not in (vc.PURE_ENV, vc.WARNED_ENV)}
    return {**env, "PYTHONPATH": str(ROOT)}


@pytest.mark.parametrize("env, says", [
    ({"CC": "/nonexistent/cc"}, "not built: no C compiler (/nonexistent/cc not found)"),
    ({vc.PURE_ENV: "1"}, "skipped (VISAFE_PURE_PYTHON=1): the pure-Python path runs"),
])
def test_the_build_step_without_a_compiler_or_forced_pure_says_so_and_builds_nothing(env, says):
    before = vc.MANIFEST.stat().st_mtime_ns if vc.MANIFEST.exists() else None
    out = subprocess.run([sys.executable, "-m", "visafe_sim_compiled.build"], capture_output=True,
                         text=True, env={**_env(), **env}, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"setup.sh: compiled build: {says}"), lines
    assert (vc.MANIFEST.stat().st_mtime_ns if vc.MANIFEST.exists() else None) == before
