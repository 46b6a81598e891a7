"""Values on new cells (DESIGN.md §3.1): an embedding's policy (``new interpolate|copy|
default``), a rule's placement of a new node (``m0 = mix(n0, n1, 0.5)``, ``m1 =
mean(n0.<a0,a1>)``), the checker's diagnostics, and the values a refined cloth gets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.check import check_text, errors_of
from gmrules.rules.parser import parse
from gmrules.rules.printer import format_file

CLOTH = """gmap 2
use "std/topology2d"
embedding rest : vec3  on vertex new interpolate
embedding vel  : vec3  on vertex = 0 new interpolate
embedding temp : float on vertex = 5 new copy
embedding tag  : int   on vertex = 4 new copy
embedding dmg  : float on vertex = 3 new default
embedding plain : float on vertex = 6

rule split_pinned(n0: <a2>) {
    left  { n0 -a0- n1:<a2> }
    right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }
    m0 = mix(n0, n1, 0.25)
    m1.rest = vec3(9, 8, 7)
}
"""
DEFAULTS = {"rest": 0.0, "vel": 0.0, "temp": 5.0, "tag": 4, "dmg": 3.0, "plain": 6.0}


@pytest.fixture(scope="module")
def symbols(tmp_path_factory: pytest.TempPathFactory):
    path = Path(tmp_path_factory.mktemp("cloth")) / "cloth.rules"
    path.write_text(CLOTH)
    return load_rules(path)


def _cloth(symbols, seed: int = 0):
    """A 3×3 grid at rest with distinct values on every vertex."""
    g = grid(3, 3)
    rng = np.random.default_rng(seed)
    n = g.count_cells(g.orbit_type("vertex"))
    for name, default in DEFAULTS.items():
        info = symbols.embeddings[name]
        g.add_embedding(name, info.type, info.orbit, default=default)
    g.set_values("rest", g.values("pos") * 2 + 0.1)
    g.set_values("vel", rng.uniform(-1, 1, (n, 3)))
    g.set_values("temp", rng.uniform(0, 100, n))
    g.set_values("tag", rng.integers(10, 99, n))
    g.set_values("dmg", rng.uniform(10, 20, n))
    g.set_values("plain", rng.uniform(10, 20, n))
    return g


def _new_vertices(g, old_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(new vertex ids, their smallest darts)."""
    index = g.cell_index(g.orbit_type("vertex"))
    new = np.flatnonzero(index.reps >= old_size)
    return new, index.reps[new].astype(np.int64)


def _vertex_of(g, darts: np.ndarray) -> np.ndarray:
    return g.cell_index(g.orbit_type("vertex")).labels[darts]


def test_split_edge_gives_a_new_vertex_the_mix_of_its_ends(symbols) -> None:
    g = _cloth(symbols)
    before = {n: g.values(n).copy() for n in DEFAULTS} | {"pos": g.values("pos").copy()}
    old_vertex = _vertex_of(g, np.arange(g.size))
    old_size = g.size
    report = apply_rule(g, "split_edge", symbols)
    assert report.applied == 24
    new, reps = _new_vertices(g, old_size)
    assert new.size == 24
    # the rep is m0 of the match's first row: m0.a0 is n0, m0.a1.a0 = m1.a0 is n1
    a0 = g.alphas[0]
    n0 = old_vertex[a0[reps]]
    n1 = old_vertex[a0[g.alphas[1][reps]]]
    assert np.all(n0 != n1)
    for name in ("pos", "rest", "vel"):
        want = (1 - 0.5) * before[name][n0] + 0.5 * before[name][n1]
        assert np.array_equal(g.values(name)[new], want), name
    assert np.array_equal(g.values("temp")[new], before["temp"][n0])  # copy: n0's value
    assert np.array_equal(g.values("tag")[new], before["tag"][n0])
    assert np.all(g.values("dmg")[new] == 3.0)
    assert np.all(g.values("plain")[new] == 6.0)  # no policy: the default, as before
    for name in ("pos", "rest", "vel", "temp", "dmg"):
        assert np.isfinite(g.values(name)).all(), name


def test_triangle_1to3_gives_the_centre_the_mean_of_the_face(symbols) -> None:
    g = _cloth(symbols, seed=1)
    face = g.cell_index(g.orbit_type("face")).labels
    vertex = _vertex_of(g, np.arange(g.size))
    rest, vel, temp = (g.values(n).copy() for n in ("rest", "vel", "temp"))
    old_size = g.size
    apply_rule(g, "triangle_1to3", symbols)
    new, reps = _new_vertices(g, old_size)
    assert new.size == 9
    # each new vertex's darts are the m1 darts of one face's match; m1.a0.a1 is n0 (old)
    corner = g.alphas[1][g.alphas[0][reps]]
    assert np.all(corner < old_size)
    for k, v in enumerate(new):
        corners = np.unique(vertex[(face[:old_size] == face[corner[k]])])
        assert corners.size == 4
        assert np.allclose(g.values("rest")[v], rest[corners].mean(axis=0), rtol=0, atol=1e-15)
        assert np.allclose(g.values("vel")[v], vel[corners].mean(axis=0), rtol=0, atol=1e-15)
        assert g.values("temp")[v] == temp[vertex[corner[k]]]  # copy: n0's vertex
    assert np.all(g.values("dmg")[new] == 3.0)


def test_an_explicit_expression_wins_over_the_placement(symbols) -> None:
    g = _cloth(symbols, seed=2)
    vertex = _vertex_of(g, np.arange(g.size))
    vel = g.values("vel").copy()
    old_size = g.size
    apply_rule(g, "split_pinned", symbols)
    new, reps = _new_vertices(g, old_size)
    assert new.size == 24
    assert np.all(g.values("rest")[new] == [9, 8, 7])
    n0 = vertex[g.alphas[0][reps]]
    n1 = vertex[g.alphas[0][g.alphas[1][reps]]]
    assert np.array_equal(g.values("vel")[new], (1 - 0.25) * vel[n0] + 0.25 * vel[n1])


def test_placements_and_policies_print_and_parse_back() -> None:
    f = parse(CLOTH)
    text = format_file(f)
    assert "m0 = mix(n0, n1, 0.25)" in text and "new interpolate" in text
    assert "embedding plain : float on vertex = 6\n" in text
    assert parse(text) == f
    assert f.decls[2].policy == "interpolate" and f.decls[7].policy is None


def test_new_stays_a_name_outside_a_declaration() -> None:
    f = parse("gmap 2\nembedding new : float on vertex = 1 new copy\n")
    assert (f.decls[1].name, f.decls[1].policy) == ("new", "copy")


DECLS = """gmap 2
embedding pos : vec3 on vertex new interpolate
embedding rest : vec3 on vertex new interpolate
embedding temp : float on vertex
embedding dmg : float on vertex new default
"""
RULE = """rule s(n0: <a2>) {{
    left  {{ n0 -a0- n1:<a2> }}
    right {{ n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }}
    {body}
}}
"""


def _diags(body: str, decls: str = DECLS) -> list[tuple[str, int, int]]:
    return [(d.code, d.line, d.col) for d in check_text(decls + RULE.format(body=body), "r.rules")]


def test_a_placement_covers_interpolated_embeddings_only() -> None:
    diags = check_text(DECLS + RULE.format(body="m0 = mix(n0, n1, 0.5)"), "r.rules")
    assert [(d.code, d.line) for d in diags] == [("W-default-embedding", 8)]
    assert diags[0].message.endswith("has no expression for temp: it gets its default value")
    assert "new interpolate" in diags[0].hint


def test_without_a_placement_interpolated_embeddings_warn() -> None:
    diags = check_text(DECLS + RULE.format(body="m0.temp = 1"), "r.rules")
    assert [(d.code, d.line) for d in diags] == [("W-default-embedding", 8)]
    assert "pos, rest:" in diags[0].message


def test_an_explicit_new_default_is_not_warned_about() -> None:
    assert _diags("m0 = mix(n0, n1, 0.5)\n    m0.temp = 2") == []


@pytest.mark.parametrize(("body", "code", "col"), [
    ("n0 = mix(n0, n1, 0.5)", "E-placement", 5),        # a preserved node
    ("m0 = n0.pos", "E-placement", 5),                   # not a combination of nodes
    ("m0 = mix(n0, n1)", "E-placement", 5),
    ("m0 = mean(n0)", "E-placement", 5),
    ("m0 = n0\n    m0 = n1", "E-placement", 5),          # placed twice (line 9)
    ("m0 = mix(n0, m1, 0.5)", "E-created-node-read", 18),
    ("m0 = mix(n0, n1, true)", "E-type", 22),
])
def test_bad_placements_are_errors(body: str, code: str, col: int) -> None:
    diags = errors_of(check_text(DECLS + RULE.format(body=body), "r.rules"))
    assert [(d.code, d.col) for d in diags] == [(code, col)]
    assert diags[0].hint


def test_interpolate_needs_a_float_type() -> None:
    diags = check_text("gmap 2\nembedding n : int on vertex new interpolate\n"
                       "embedding b : bool on vertex new copy\n", "e.rules")
    assert [(d.code, d.line, d.col) for d in diags] == [("E-policy-type", 2, 1)]
    assert "new copy" in diags[0].hint


def test_two_policies_for_one_embedding_conflict() -> None:
    text = ("gmap 2\nembedding t : float on vertex new copy\n"
            "embedding t : float on vertex\nembedding t : float on vertex new interpolate\n")
    assert [(d.code, d.line) for d in check_text(text, "e.rules")] == [
        ("E-embedding-conflict", 4)]


SCENE = """gmap 2
use "std/topology2d"
embedding temp : float on vertex = 1{policy}
attribute warm(v: vertex) {{ v.temp = v.temp * 1.01 }}
scene s {{
    mesh grid(2, 2)
    step {{ {step}; apply split_edge }}
    run 2 steps
}}
"""


@pytest.mark.parametrize(("policy", "step", "warned"), [
    ("", "warm", True), (" new interpolate", "warm", False), (" new default", "warm", False),
    ("", "integrate verlet", False)])
def test_a_scene_warns_when_a_rewrite_leaves_what_it_reads_at_the_default(
        policy: str, step: str, warned: bool) -> None:
    diags = [d for d in check_text(SCENE.format(policy=policy, step=step), "scene.rules")
             if d.code != "W-no-integrate"]
    assert [(d.code, d.line, d.col) for d in diags] == (
        [("W-new-cell-default", 7, 18)] if warned else [])
    if warned:
        assert "gets the default value of temp, which the scene reads" in diags[0].message
        assert "new interpolate" in diags[0].hint


RUN = """gmap 2
use "std/mass_spring"
use "std/mass2d"
use "std/topology2d"
param ea = 20.0, density = 0.5, gx = 0, gy = 0, gz = 0, dt = 0.001
scene cloth {
    mesh grid(3, 3, tri="alternate")
    init { rest_state; edge_springs; corner_mass; lump_mass }
    step { apply split_edge_tri once; spring; integrate symplectic_euler }
    run 3 steps
}
"""


def test_a_cloth_at_rest_refined_at_run_time_stays_at_rest(tmp_path: Path) -> None:
    """A cloth at rest, refined at run time: the new vertices' rest, vel, k and mass are
    finite and consistent, so no spring pulls and nothing moves."""
    from gmrules.engine.run.options import RunOptions
    from gmrules.engine.run.runner import Runner
    from gmrules.engine.run.scene import setup_scene

    path = tmp_path / "cloth.rules"
    path.write_text(RUN)
    assert [d.code for d in check_text(RUN, str(path))] == []
    setup = setup_scene(path)
    start = setup.gmap.values("pos").copy()
    runner = Runner(setup, RunOptions(steps=3, backend="numpy"))
    runner.run()
    g = runner.gmap
    assert g.count_cells(g.orbit_type("vertex")) == 16 + 3
    for name in ("pos", "rest", "vel", "k", "l0", "mass"):
        assert np.isfinite(g.values(name)).all(), name
    assert np.array_equal(g.values("pos")[:16], start)
    assert np.array_equal(g.values("rest"), g.values("pos"))
    assert np.all(g.values("vel") == 0)
    assert np.all(g.values("mass") > 0)
