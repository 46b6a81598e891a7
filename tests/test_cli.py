"""The ``gmrules`` command, called through ``main([...])``."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from importlib import metadata

import meshio
import numpy as np
import pytest
from gmrules.engine import cli
from gmrules.engine.errors import MeshError
from gmrules.engine.mesh.generators import box_cells, grid_cells

# Hand-computed characteristics of small generated meshes.
#   grid:3x2      4×3 vertices; 3·3 + 4·2 = 17 edges; 6 quads × 8 darts; 2·(3+2) boundary edges
#   grid:3x2:tri  the same plus 6 diagonals; 12 triangles × 6 darts
#   box:2x2x2     27 vertices; 3·(2·3·3) edges; 3·(3·2·2) faces; 8 hexes × 48 darts;
#                 6 sides × 4 quads × 8 free darts
#   box:2x2x2:tet 6 tets per hex (Kuhn): edges 54 + 36 face diagonals + 8 body diagonals;
#                 faces from Euler (1 = V − E + F − T); 48 tets × 24 darts; 48 boundary triangles
#   line:5        6 vertices, 5 segments × 2 darts, 2 free α1 darts at the ends
EXPECTED = {
    "grid:3x2": (2, 48, [12, 17, 6], [0, 0, 20]),
    "grid:3x2:tri": (2, 72, [12, 23, 12], [0, 0, 20]),
    "box:2x2x2": (3, 384, [27, 54, 36, 8], [0, 0, 0, 192]),
    "box:2x2x2:tet": (3, 1152, [27, 98, 120, 48], [0, 0, 0, 288]),
    "line:5": (1, 10, [6, 5], [0, 2]),
}


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0
    assert out.strip() == f"gmrules {metadata.version('gmrules')}"


def test_help_lists_info(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0
    assert "info" in out


@pytest.mark.parametrize("spec", EXPECTED)
def test_info_json(capsys, spec):
    dim, n_darts, cells, free = EXPECTED[spec]
    code, out, err = run(capsys, "info", spec, "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    assert list(data) == ["dimension", "darts", "cells", "components", "free_darts", "euler",
                          "valid"]
    assert data["dimension"] == dim
    assert data["darts"] == n_darts
    assert data["cells"] == {str(i): c for i, c in enumerate(cells)}
    assert data["components"] == 1
    assert data["free_darts"] == {str(i): c for i, c in enumerate(free)}
    assert data["euler"] == 1
    assert data["valid"] is True


@pytest.mark.parametrize("spec", EXPECTED)
def test_info_text(capsys, spec):
    dim, n_darts, cells, free = EXPECTED[spec]
    code, out, err = run(capsys, "info", spec)
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == f"{spec}: {dim}-G-map"
    counts = ", ".join(f"#{i}-cells={c}" for i, c in enumerate(cells))
    assert lines[1] == f"#Darts={n_darts}, {counts}, #ccs=1"
    assert lines[2] == "free darts: " + ", ".join(f"a{i}={c}" for i, c in enumerate(free))
    assert lines[3] == "Euler characteristic: 1"
    assert lines[4] == "valid: yes"
    assert "embedding pos: vec3 on vertex" in lines


def test_info_reads_a_mesh_file(capsys, tmp_path):
    points, cells = grid_cells(3, 2, tri="right")
    path = tmp_path / "plate.vtu"
    meshio.write(str(path), meshio.Mesh(points, cells, point_data={"T": points[:, 0]}))
    code, out, _ = run(capsys, "info", str(path), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["cells"] == {"0": 12, "1": 23, "2": 12}
    code, out, _ = run(capsys, "info", str(path))
    assert "embedding T: float on vertex" in out


def test_missing_file_is_a_user_error(capsys, tmp_path):
    missing = tmp_path / "nope.vtu"
    code, out, err = run(capsys, "info", str(missing))
    assert code == 1 and out == ""
    assert err.startswith("gmrules: error: ")
    assert "nope.vtu" in err
    assert "Traceback" not in err


def test_unreadable_file_is_a_user_error(capsys, tmp_path):
    bad = tmp_path / "garbage.vtu"
    bad.write_text("this is not a mesh\n")
    code, _, err = run(capsys, "info", str(bad))
    assert code == 1
    assert err.startswith("gmrules: error: ") and "garbage.vtu" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("spec", ["grid:0x3", "box:2x2:tet", "grid:3x2:hex", "line:x"])
def test_bad_spec_is_a_user_error(capsys, spec):
    code, out, err = run(capsys, "info", spec)
    assert code == 1 and out == ""
    assert err.startswith("gmrules: error: ")
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    "argv", [[], ["info"], ["frobnicate"], ["info", "grid:2x2", "--bogus"]],
    ids=["no-command", "no-mesh", "unknown-command", "unknown-option"],
)
def test_usage_errors_exit_2(capsys, argv):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "usage:" in err


def _fake_command(exc: BaseException) -> types.ModuleType:
    mod = types.ModuleType("cli_fake")
    mod.HELP = "a command that fails"
    mod.configure = lambda parser: None

    def fail(args):
        raise exc

    mod.run = fail
    return mod


def test_registered_command_user_error_exits_1(capsys, monkeypatch):
    monkeypatch.setitem(cli.SUBCOMMANDS, "fake", _fake_command(MeshError("bad", "spec")))
    code, _, err = run(capsys, "fake")
    assert code == 1
    assert err == "gmrules: error: bad\n"


def test_other_exceptions_are_bugs_and_propagate(capsys, monkeypatch):
    monkeypatch.setitem(cli.SUBCOMMANDS, "fake", _fake_command(RuntimeError("a bug")))
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["fake"])


def test_python_dash_m(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "gmrules.engine", "--version"],
                          capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"gmrules {metadata.version('gmrules')}"


# ------------------------------------------------------------ the acceptance check


def _counts_from_connectivity(tets: np.ndarray) -> dict[str, object]:
    """The info of a tetrahedral mesh computed from its connectivity alone (no G-map)."""
    pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    triples = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
    t = np.sort(tets, axis=1)
    edges = np.unique(np.concatenate([t[:, p] for p in pairs]), axis=0)
    faces, uses = np.unique(np.concatenate([t[:, f] for f in triples]), axis=0,
                            return_counts=True)
    assert uses.max() == 2                      # a manifold: each triangle in 1 or 2 tets
    v, e, f, n = np.unique(tets).size, len(edges), len(faces), len(tets)
    return {
        "dimension": 3,
        "darts": 24 * n,                         # 4 triangles × 6 darts per tet
        "cells": {"0": v, "1": e, "2": f, "3": n},
        "components": 1,
        "free_darts": {"0": 0, "1": 0, "2": 0, "3": 6 * int((uses == 1).sum())},
        "euler": v - e + f - n,
        "valid": True,
    }


def test_acceptance_box_20x10x10_tet(capsys):
    code, out, _ = run(capsys, "info", "--json", "box:20x10x10:tet")
    assert code == 0
    got = json.loads(out)
    _, cells = box_cells(20, 10, 10, kind="tet")
    assert got == _counts_from_connectivity(cells["tetra"])
    # and from first principles, for a 20×10×10 Kuhn-split box
    v = 21 * 11 * 11
    e = (20 * 11 * 11 + 21 * 10 * 11 + 21 * 11 * 10          # axis edges
         + 20 * 10 * 11 + 20 * 11 * 10 + 21 * 10 * 10          # one diagonal per square
         + 20 * 10 * 10)                                       # one diagonal per cube
    n = 6 * 20 * 10 * 10
    boundary = 2 * 2 * (20 * 10 + 20 * 10 + 10 * 10)           # triangles on the 6 sides
    assert got["cells"] == {"0": v, "1": e, "2": 1 - v + e + n, "3": n}
    assert got["free_darts"]["3"] == 6 * boundary
    assert got["euler"] == 1
