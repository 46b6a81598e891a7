"""The package layout: the public API, the rooms and their import contracts."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import gmrules.engine
import gmrules.testing
import pytest

ROOT = Path(__file__).resolve().parents[1]

#: what the README, ARCHITECTURE.md and the docstrings show users importing
DOCUMENTED_ENGINE = ["GMap", "grid", "box", "polyline", "from_spec", "load_mesh", "read_mesh",
                     "write_mesh", "TimeSeriesWriter", "load_rules", "apply_rule", "apply_named",
                     "run_scene", "Runner", "RunOptions", "RunReport", "setup_scene", "explain",
                     "GmrulesError", "MeshError", "DivergenceError", "InvalidGMapError"]
DOCUMENTED_TESTING = ["gmaps", "darts", "sew_ops", "apply_ops", "assert_valid",
                      "assert_gmaps_equal", "check_rule", "assert_keeps_valid",
                      "assert_batch_equals_sequential", "assert_preserves_euler",
                      "assert_rest_stays_at_rest", "assert_conserves", "run_checked"]


@pytest.mark.parametrize("name", DOCUMENTED_ENGINE)
def test_documented_engine_names_import(name: str) -> None:
    assert name in gmrules.engine.__all__
    module = __import__("gmrules.engine", fromlist=[name])  # what `from ... import` does
    assert getattr(module, name) is getattr(gmrules.engine, name)


@pytest.mark.parametrize("name", DOCUMENTED_TESTING)
def test_documented_testing_names_import(name: str) -> None:
    assert name in gmrules.testing.__all__
    assert callable(getattr(gmrules.testing, name))


def test_every_engine_export_resolves_and_unknown_names_fail() -> None:
    for name in gmrules.engine.__all__:
        assert getattr(gmrules.engine, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = gmrules.engine.nope  # type: ignore[attr-defined]


def _modules() -> list[str]:
    out = []
    for folder, package in (("engine", "gmrules.engine"), ("rules", "gmrules.rules"),
                            ("physics", "gmrules.physics"), ("testing", "gmrules.testing"),
                            ("editors", "gmrules.editors")):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "__main__.py":
                continue
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            out.append(".".join((package, *parts)))
    return out


def test_every_module_imports_on_its_own() -> None:
    """Each module imports first, in a fresh set of gmrules modules (no hidden cycle that
    only the usual import order avoids)."""
    code = """
import importlib, sys
for name in sys.argv[1:]:
    for m in [m for m in sys.modules if m.startswith("gmrules")]:
        del sys.modules[m]
    importlib.import_module(name)
print("ok", len(sys.argv) - 1)
"""
    modules = _modules()
    out = subprocess.run([sys.executable, "-c", code, *modules], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == f"ok {len(modules)}"


def test_importing_the_engine_is_cheap() -> None:
    code = ("import sys, gmrules.engine; "
            "print(sorted(m for m in ('meshio', 'numba', 'gmrules.engine.run') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_run_command_imports_only_what_it_needs(tmp_path: Path) -> None:
    """``gmrules run`` of the README's scene (3 steps) imports neither ``explain`` nor the
    printer, nor scipy.sparse (static and implicit solves only), scipy.linalg (numba's BLAS
    probe is skipped, :mod:`gmrules.engine.gmap.numba_start`), meshio (frames are written by
    gmrules' own VTU writer), networkx or hypothesis, nor
    the editors' lexer and Pygments, nor matplotlib, Pillow, tqdm or the renderer
    (``--preview``, a bar on a terminal only)."""
    scene = ROOT / "examples" / "tearing_cloth.rules"
    code = ("import sys; from gmrules.engine.cli.main import main; "
            f"code = main(['run', {str(scene)!r}, '--steps', '3', '--out', {str(tmp_path)!r}]); "
            "print(code, sorted(m for m in ('scipy.sparse', 'scipy.linalg', 'meshio', 'networkx', "
            "'hypothesis', 'gmrules.engine.run.plan_text', 'gmrules.rules.printer', "
            "'gmrules.editors', 'pygments', "
            "'matplotlib', 'PIL', 'tqdm', 'gmrules.engine.study.render', "
            "'gmrules.engine.mesh.surface') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "0 []"


def _contracts() -> list[dict]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    return config["contracts"]


def test_every_room_is_in_the_layer_contract_and_the_architecture_note() -> None:
    layers = next(c for c in _contracts() if c["type"] == "layers")
    named = {room.strip() for layer in layers["layers"] for room in layer.split("|")}
    rooms = {p.name for p in (ROOT / "engine").iterdir()
             if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms == named
    note = (ROOT / "ARCHITECTURE.md").read_text()
    for room in rooms:
        assert f"`engine/{room}/`" in note, room
    top = [p.stem for p in (ROOT / "engine").glob("*.py")]
    assert sorted(top) == ["__init__", "__main__", "errors"]  # everything else is in a room


def test_the_readme_links_the_architecture_note() -> None:
    assert "ARCHITECTURE.md" in (ROOT / "README.md").read_text()


def test_explain_is_the_function_whatever_was_imported_first() -> None:
    """``gmrules.engine.run.explain`` is the function even after every module of the run
    room was imported (a submodule named ``explain`` used to replace it once loaded, so
    ``gmrules explain`` failed depending on what ran before)."""
    code = ("import importlib, pkgutil, gmrules.engine.run as r; "
            "[importlib.import_module(f'gmrules.engine.run.{m.name}') "
            "for m in pkgutil.iter_modules(r.__path__)]; "
            "from gmrules.engine.run import explain; print(callable(explain) and "
            "explain.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "gmrules.engine.run.plan_text"


def test_numba_starts_without_scipy_linalg_and_still_has_blas() -> None:
    """After :func:`numba_start.start`, numba functions load without scipy.linalg, and
    ``np.dot`` in numba code and scipy.linalg itself still work when first used."""
    code = ("import sys; from gmrules.engine.gmap import numba_start; numba_start.start(); "
            "import numba, numpy as np; "
            "f = numba.njit(lambda a: a.sum()); f(np.ones(3)); "
            "before = 'scipy.linalg' in sys.modules; "
            "g = numba.njit(lambda a, b: np.dot(a, b)); "
            "import scipy.linalg; "
            "print(before, g(np.ones(3), np.ones(3)), float(scipy.linalg.det(np.eye(2))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.split() == ["False", "3.0", "1.0"]
