"""``std/coarsen2d``: the edge collapse ``collapse_edge_tri``, the inverse of
``split_edge_tri``.

- A clean ``gmrules check`` of the file.
- Refine, then coarsen: on triangle grids (a single case and hypothesis-drawn ones, with one
  to three rounds of ``refine_edge_tri`` at random edges), collapsing the vertices the
  splits made until none is left gives back the original numbers of vertices, edges and
  faces and the original triangles (exact), a valid G-map of triangles without double
  edges (no two edges join the same two vertices), the original total rest area (1e-12
  relative: the rest area the masses are lumped from), and positive rest areas; the ends
  keep their positions and velocities.
- The guard, one condition at a time, on one split edge: a vertex whose rest is off the
  straight segment (by 1e-6 m), a fixed vertex, a vertex that split_edge_tri made (no
  level) and a collapse that would turn a triangle over are refused; of two joined new
  vertices the newer one goes first.
- Batch = sequential and validity on random G-maps (``gmrules.testing.check_rule``), refined
  first so that the rule has vertices to collapse, and on refined grids with shuffled dart
  numbers (overlapping candidates in every order).
- Mass: a scene with ``corner_mass; lump_mass`` in its init keeps its total mass to 1e-12
  relative through splits and collapses (``assert_conserves``), its momentum in a uniform
  drift, and a body at rest stays at rest (|vel| ≤ 1e-9 m/s,
  ``assert_rest_stays_at_rest``).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh import from_cells
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules, prepare_embeddings
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing import assert_conserves, assert_rest_stays_at_rest, check_rule
from gmrules.testing.rules import assert_batch_equals_sequential, assert_keeps_valid
from gmrules.testing.strategies import assert_valid, relabel
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

RULE = "collapse_edge_tri"
RULES = (RULE, "collapse_edge_tri_boundary", "collapse_edge_tri_mixed")


@pytest.fixture(scope="module")
def rules():
    return load_rules("std/topology2d", "std/coarsen2d")


def test_coarsen2d_checks_clean() -> None:
    with importlib.resources.as_file(std_folder() / "coarsen2d.rules") as path:
        assert check_files([path]) == []


# ------------------------------------------------------------------------ helpers


def counts(g: GMap) -> tuple[int, int, int]:
    return tuple(g.n_cells().values())  # type: ignore[return-value]


def prepared(g: GMap, symbols) -> GMap:
    """``g`` with the embeddings the rules read, ``rest`` = ``pos``."""
    prepare_embeddings(g, RULE, symbols)
    prepare_embeddings(g, "refine_edge_tri", symbols)
    g.set_values("rest", np.asarray(g.values("pos"), dtype=np.float64).copy())
    return g


def triangles(g: GMap, name: str = "rest") -> np.ndarray:
    """Corner values (F, 3, 3) of every face (from its representative dart)."""
    d = g.one_dart_per_cell("face")
    vid = g.cell_index("vertex").labels
    x = np.asarray(g.values(name), dtype=np.float64)
    return np.stack([x[vid[d]], x[vid[g.alpha(d, 0)]], x[vid[g.alpha(d, 1, 0)]]], axis=1)


def areas(g: GMap, name: str = "rest") -> np.ndarray:
    t = triangles(g, name)
    return np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1) / 2


def triangle_set(g: GMap, name: str = "rest") -> set[tuple]:
    """The faces as sets of corner values (rounded to 1e-12 m)."""
    return {tuple(sorted(map(tuple, np.round(t, 12)))) for t in triangles(g, name)}


def face_sizes(g: GMap) -> set[int]:
    return set(np.bincount(g.cell_index("face").labels[g.darts()]).tolist())


def assert_no_double_edge(g: GMap) -> None:
    """No two edges join the same two vertices (the link condition's consequence)."""
    d = g.one_dart_per_cell("edge")
    vid = g.cell_index("vertex").labels
    ends = np.sort(np.stack([vid[d], vid[g.alpha(d, 0)]], axis=1), axis=1)
    assert np.all(ends[:, 0] != ends[:, 1]), "an edge with both ends at one vertex"
    assert np.unique(ends, axis=0).shape[0] == ends.shape[0], "two edges join two vertices"


def new_vertex_darts(g: GMap) -> np.ndarray:
    """The darts of the vertices a split made (level > 0)."""
    darts = g.darts()
    level = np.asarray(g.values("level"))[g.cell_index("vertex").labels[darts]]
    return darts[level > 0]


def coarsen_all(g: GMap, symbols) -> int:
    """Collapse the vertices splits made until none can be; the number of collapses."""
    done = 0
    for _ in range(50):
        if new_vertex_darts(g).size == 0:
            break
        applied = 0
        for rule in RULES:
            report = apply_rule(g, rule, symbols, "at", at=new_vertex_darts(g),
                                anchor="hook")
            assert_valid(g)
            applied += report.applied
        if applied == 0:
            break
        done += applied
    return done


def refine(g: GMap, symbols, darts: np.ndarray) -> int:
    report = apply_rule(g, "refine_edge_tri", symbols, "at", at=darts, anchor="hook")
    assert_valid(g)
    return report.applied


# ------------------------------------------------------------ refine, then coarsen


@pytest.mark.parametrize("tri", ["right", "left"])
def test_collapsing_every_split_gives_the_grid_back(rules, tri: str) -> None:
    g = prepared(grid(4, 3, size=(2.0, 1.5), tri=tri), rules)
    before, area0, tris0 = counts(g), areas(g).sum(), triangle_set(g)
    split = apply_rule(g, "refine_edge_tri", rules).applied
    assert split > 0 and counts(g) != before
    collapsed = coarsen_all(g, rules)
    assert collapsed == split
    assert counts(g) == before and triangle_set(g) == tris0
    assert face_sizes(g) == {6}
    assert_no_double_edge(g)
    assert abs(areas(g).sum() - area0) <= 1e-12 * area0
    assert np.all(areas(g) > 0)


def test_the_collapse_puts_the_triangles_back_at_the_end(rules) -> None:
    """A single split of the shared edge of two triangles, then its collapse: the same two
    triangles (corner positions and rest positions), the ends' values kept."""
    pts = np.array([[0, 0, 0], [2, 0, 0], [1, 1.5, 0], [1.2, -1, 0]], float)
    g = prepared(from_cells(pts, {"triangle": [[0, 1, 2], [1, 0, 3]]}), rules)
    g.set_values("vel", np.arange(12, dtype=np.float64).reshape(4, 3))
    tris0 = triangle_set(g, "pos")
    vel0 = {tuple(p): tuple(v) for p, v in zip(g.values("pos"), g.values("vel"), strict=True)}
    assert refine(g, rules, np.array([0])) == 1
    assert counts(g) == (5, 8, 4)
    assert coarsen_all(g, rules) == 1
    assert counts(g) == (4, 5, 2)
    assert triangle_set(g, "pos") == tris0 and triangle_set(g, "rest") == tris0
    for p, v in zip(g.values("pos"), g.values("vel"), strict=True):
        assert vel0[tuple(p)] == tuple(v)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(w=st.integers(1, 5), h=st.integers(1, 4), tri=st.sampled_from(["right", "left"]),
       seeds=st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=3))
def test_refined_random_grids_coarsen_back(w: int, h: int, tri: str,
                                           seeds: list[int]) -> None:
    """Rounds of split_edge_tri at random edges, then collapses of every new vertex: the
    original counts, no double edge, the rest area kept, valid at every step."""
    symbols = load_rules("std/topology2d", "std/coarsen2d")
    g = prepared(grid(w, h, size=(1.0 + w, 0.5 + h), tri=tri), symbols)
    before, area0, tris0 = counts(g), areas(g).sum(), triangle_set(g)
    split = 0
    for seed in seeds:
        darts = g.darts()
        pick = np.random.default_rng(seed).random(darts.size) < 0.3
        split += refine(g, symbols, darts[pick])
        assert_no_double_edge(g)
    collapsed = coarsen_all(g, symbols)
    assert collapsed == split
    assert counts(g) == before
    assert triangle_set(g) == tris0
    assert_no_double_edge(g)
    assert abs(areas(g).sum() - area0) <= 1e-12 * area0
    assert np.all(areas(g) > 0)


# ------------------------------------------------------------------------ the guard


def two_triangles_split(rules, **change: object) -> GMap:
    """Two triangles sharing the edge 0-1, that edge split once (M at its midpoint)."""
    pts = np.array([[0, 0, 0], [2, 0, 0], [1, 1.5, 0], [1.2, -1, 0]], float)
    g = prepared(from_cells(pts, {"triangle": [[0, 1, 2], [1, 0, 3]]}), rules)
    assert refine(g, rules, np.array([0])) == 1
    return g


def collapses(g: GMap, rules) -> int:
    return sum(apply_rule(g.copy(), rule, rules).applied for rule in RULES)


def mid_vertex(g: GMap) -> int:
    return int(np.flatnonzero(np.asarray(g.values("level")) > 0)[0])


def test_the_guard_admits_the_split_vertex(rules) -> None:
    assert collapses(two_triangles_split(rules), rules) == 1


def test_the_guard_refuses_a_vertex_off_the_straight_rest_segment(rules) -> None:
    g = two_triangles_split(rules)
    rest = np.asarray(g.values("rest"), dtype=np.float64).copy()
    rest[mid_vertex(g), 1] += 1e-6  # the rest area would change by 1e-6 m²
    g.set_values("rest", rest)
    assert collapses(g, rules) == 0


def test_the_guard_refuses_a_fixed_vertex(rules) -> None:
    g = two_triangles_split(rules)
    fixed = np.asarray(g.values("fixed"), dtype=bool).copy()
    fixed[mid_vertex(g)] = True
    g.set_values("fixed", fixed)
    assert collapses(g, rules) == 0


def test_the_guard_refuses_a_collapse_that_turns_a_triangle_over(rules) -> None:
    """M pulled across the line of its ends' neighbour: the triangles beside MP would turn
    over when P takes M's place (the current positions, not the rest)."""
    g = two_triangles_split(rules)
    pos = np.asarray(g.values("pos"), dtype=np.float64).copy()
    m = mid_vertex(g)
    pos[m] = [1.0, -3.0, 0.0]  # beyond D = (1.2, -1): MQD and MPD are turned over now
    g.set_values("pos", pos)
    assert collapses(g, rules) == 0
    pos[m] = [1.0, 0.2, 0.0]  # moved, not turned: the collapse is allowed
    g.set_values("pos", pos)
    assert collapses(g, rules) == 1


def test_a_vertex_split_edge_tri_made_has_no_level_and_stays(rules) -> None:
    """std/topology2d's split_edge_tri records no level: coarsen2d does not undo it."""
    pts = np.array([[0, 0, 0], [2, 0, 0], [1, 1.5, 0], [1.2, -1, 0]], float)
    g = prepared(from_cells(pts, {"triangle": [[0, 1, 2], [1, 0, 3]]}), rules)
    assert apply_rule(g, "split_edge_tri", rules, "at", at=np.array([0]),
                      anchor="hook").applied == 1
    assert collapses(g, rules) == 0


def test_the_newer_vertex_goes_first(rules) -> None:
    """A vertex joined to a newer one is not collapsed before it."""
    g = prepared(grid(1, 1, size=(2.0, 2.0), tri="right"), rules)
    inner = g.darts()[g.alpha(g.darts(), 2) != g.darts()]
    assert refine(g, rules, inner[:1]) == 1  # the diagonal
    assert apply_rule(g, "refine_edge_tri", rules).applied >= 1  # sides of its triangles
    level = np.asarray(g.values("level"))
    first = apply_rule(g.copy(), RULE, rules)
    collapsed_level = {float(level[v]) for v in
                       g.cell_index("vertex").labels[np.asarray(first.taken).ravel()]}
    assert collapsed_level == {float(level.max())}


# ------------------------------------------------------------------ random G-maps


def refined(symbols):
    def prepare(g: GMap) -> None:
        prepared(g, symbols)
        apply_rule(g, "refine_edge_tri", symbols)
    return prepare


@pytest.mark.parametrize("rule", [*RULES, "refine_edge_tri"])
def test_the_rules_on_random_gmaps(rules, rule: str) -> None:
    """Validity and batch = sequential on random 2-G-maps (quads, triangles, holes, re-sewn
    edges), refined by refine_edge_tri first so that there are vertices to collapse; the
    Euler characteristic is kept."""
    check_rule(rule, rules, dim=2, euler=0, max_examples=15, max_cells=10,
               prepare=refined(rules))


# ------------------------------------------------------------------------ in a scene

#: a flat cloth at rest, no gravity: refined on the left half at step 1 and on the bottom
#: rows at step 2, coarsened everywhere from step 4 on; ``{vel}`` is its initial velocity
SCENE = """gmap 2
use "std/van_gelder"
use "std/bending"
use "std/mass2d"
use "std/coarsen2d"
param young = 2.0e5, thickness = 0.0005, density = 0.3, kd = 0.002
param gx = 0.0, gy = 0.0, gz = 0.0, dt = 0.0005
# reads pos, which the step writes, so that (like rest_state) it runs once, not again on
# the cells a rewrite touches: new vertices get their velocity from the split
attribute drift(v: vertex) {{
    v.vel = 0 * v.pos + {vel}
}}
scene s {{
    mesh grid(6, 6, size=(1, 1), tri="right")
    init {{ rest_state; drift; van_gelder; corner_mass; lump_mass }}
    step {{
        force = vec3(gx, gy, gz) * mass
        face_spring
        dihedral_bending
        integrate symplectic_euler
        apply {{
            collapse_edge_tri at step >= 4
            collapse_edge_tri_boundary at step >= 4
            collapse_edge_tri_mixed at step >= 4
            refine_edge_tri at (step == 1 and n0.rest.x < 0.5) or (step == 2 and n0.rest.y < 0.4)
        }}
    }}
    run 8 steps
}}
"""


def scene(tmp_path: Path, vel: str = "vec3(0, 0, 0)") -> Path:
    path = tmp_path / "cloth.rules"
    path.write_text(SCENE.format(vel=vel), encoding="utf-8")
    return path


def test_a_cloth_at_rest_refined_and_coarsened_stays_at_rest(tmp_path: Path) -> None:
    for rule in (*RULES, "refine_edge_tri"):
        if rule == "collapse_edge_tri_boundary":
            continue  # a 6 x 6 grid with right diagonals has no such configuration
        run = assert_rest_stays_at_rest(scene(tmp_path), rule, tol=1e-9)
        assert run.applied > 0


def test_refining_and_coarsening_conserve_the_mass(tmp_path: Path) -> None:
    """Σ mass (kg) after every step, to 1e-12 relative, through both splits and collapses;
    at the end the grid's 49 vertices are back."""
    for rule in ("refine_edge_tri", RULE):
        run = assert_conserves(scene(tmp_path), rule, "mass", rtol=1e-12)
    assert run.runner.gmap.count_cells("vertex") == 49


def test_a_drifting_cloth_keeps_its_momentum(tmp_path: Path) -> None:
    """A uniform velocity (no force): Σ m v kept to 1e-12 relative by splits (interpolated
    velocity, re-lumped masses) and collapses (P keeps its velocity)."""
    for rule in ("refine_edge_tri", RULE):
        assert_conserves(scene(tmp_path, "vec3(0.3, -0.1, 0.2)"), rule, "momentum",
                         rtol=1e-12)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(w=st.integers(1, 4), h=st.integers(1, 3), tri=st.sampled_from(["right", "alternate"]),
       seed=st.integers(0, 2**32 - 1))
def test_collapses_on_shuffled_refined_grids(w: int, h: int, tri: str, seed: int) -> None:
    """Refined grids with shuffled dart numbers: overlapping collapse candidates in every
    order exercise the greedy selection; batch = sequential, valid."""
    symbols = load_rules("std/topology2d", "std/coarsen2d")
    g = prepared(grid(w, h, tri=tri), symbols)
    apply_rule(g, "refine_edge_tri", symbols)
    apply_rule(g, "refine_edge_tri", symbols)
    g = relabel(g, np.random.default_rng(seed).permutation(g.darts()))
    applied = 0
    for rule in RULES:
        applied += assert_batch_equals_sequential(rule, g, symbols).applied
        assert_keeps_valid(rule, g, symbols)
    assert applied > 0
