"""Rule plans, anchored matching (labels, arcs, loops, injectivity, guards, several hooks),
``at``/``once`` selection and the greedy choice of non-overlapping matches."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.errors import MatchError
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite import matcher
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.rewrite.matcher import greedy, match_all
from gmrules.engine.rewrite.plan import plan_rule
from gmrules.rules.errors import CheckError
from gmrules.rules.parser import parse
from gmrules.rules.symbols import collect
from gmrules.testing.strategies import relabel

from tests.conftest import make_polygons


def rule_of(text: str, dim: int = 2):
    f = parse(f"gmap {dim}\nembedding pos : vec3 on vertex\n{text}")
    symbols = collect([f])
    return next(iter(symbols.rules.values())), symbols


@pytest.fixture(scope="module")
def std2():
    return load_rules("std/topology2d", "std/flip2d")


# ------------------------------------------------------------------------------ plans


def test_plan_of_split_edge(std2):
    p = plan_rule(std2.rules["split_edge"], 2)
    assert p.hooks == ("n0",) and p.hook_types == ((2,),)
    assert p.left == ("n0", "n1") and p.tree == (("n1", "n0", 0),)
    assert p.kept == ("n0", "n1") and p.new == ("m0", "m1") and p.deleted == ()
    assert p.right_labels["m0"] == (2,)
    assert ("m0", 1, "m1") in p.right_arcs


def test_plan_keeps_header_order():
    rule, _ = rule_of("rule r(n0: <a2,a0>) { left { n0 } right { n0:<a0,_> -a1- m:<_,_> "
                      "m -a0- m  m -a2- m } }")
    p = plan_rule(rule, 2)
    assert p.hook_types == ((2, 0),)
    assert p.label_frees("n0") == ((1, 0),)  # position 1 (a0) loses its implicit link


@pytest.mark.parametrize("text", [
    "rule r(n0: <a0>) { left { n0  n1:<a0> } right { n0  n1 } }",          # n1 unreachable
    "rule r(n0: <a0>, n1: <a0>) { left { n0 -a2- n1 } right { n0 n1 } }",   # parts joined
    "rule r(n0: <a0>) { left { n0 -a1- n1:<a0,a1> } right { n0 n1 } }",    # label length
    "rule r(n0: <a0>) { left { n0 } right { n0 -a1- m } }",                # new, no label
])
def test_plan_rejects_shapes_it_cannot_run(text):
    rule, _ = rule_of(text)
    with pytest.raises(CheckError) as info:
        plan_rule(rule, 2)
    assert info.value.errors[0].rule == "r"


# --------------------------------------------------------------------------- matching


def test_candidates_and_matches_of_unsew(two_quads, std2):
    report = apply_rule(two_quads, "unsew_faces", std2)
    assert report.candidates == 8  # edges-in-face
    assert report.matches == 2     # both sides of the one sewn edge
    assert report.applied == 1     # they cover the same darts: the first is taken
    assert report.taken.tolist() == [0]
    assert two_quads.is_free(np.arange(16), 2).all()


def test_injectivity_rejects_a_free_alpha0(std2):
    g = make_polygons([4])
    g.add_embedding("pos", "vec3", "vertex")
    g.unlink_alpha(0, 0)  # darts 0 and 1 become a0-free: n1 = n0.a0 = n0 there
    g.is_valid(raise_=True)
    m = match_all(g, plan_rule(std2.rules["split_edge"], 2))
    labels = g.cell_index((2,)).labels
    assert not m.matched[labels[0]] and not m.matched[labels[1]]
    assert m.matched.sum() == m.count - 2


@pytest.mark.parametrize(("files", "rule"), [
    (("std/topology2d",), "split_edge_tri"), (("std/flip2d",), "edge_flip"),
    (("std/refine2d",), "refine_red"), (("std/refine2d",), "refine_green"),
    (("std/refine2d",), "red_green_split")])
def test_injectivity_by_sorting_the_survivors_equals_the_permutation_check(files, rule,
                                                                            monkeypatch):
    """The two injectivity checks of a rule matched at every dart (the permutation one,
    and the sort of the rows of candidates that passed the arc checks, taken when they are
    few) reject the same candidates: on quads, on triangles, and on faces with midpoints."""
    symbols = load_rules(*files)
    plan = plan_rule(symbols.rules[rule], 2)
    maps = [grid(3, 2), grid(3, 2, tri="alternate")]
    mid = grid(3, 2, tri="alternate")
    mid.add_embedding("refine_edge", "bool", "edge",
                      values=np.arange(mid.count_cells("edge")) % 3 == 0)
    apply_rule(mid, "red_green_split", load_rules("std/refine2d"))
    maps.append(mid)
    for g in maps:
        got = []
        for sparse in (0, 10**9):  # by sorting the survivors always, never
            monkeypatch.setattr(matcher, "SPARSE_SURVIVORS", sparse)
            got.append(match_all(g, plan).matched.copy())
        np.testing.assert_array_equal(got[0], got[1])


def test_labels_check_triangles(std2):
    quads = grid(2, 1)
    assert apply_rule(quads, "edge_flip", std2).matches == 0
    tris = grid(1, 1, tri="right")
    report = apply_rule(tris, "edge_flip", std2)
    assert (report.matches, report.applied) == (2, 1)


def test_loops_check_free_alphas(std2):
    g = grid(2, 1, tri="right")  # 4 triangles, sewn
    assert apply_rule(g.copy(), "sierpinski", std2).matches == 0
    apply_rule(g, "unsew_faces", std2)
    assert apply_rule(g, "sierpinski", std2).applied == 4


def test_guard_is_evaluated_at_the_representative_dart():
    rule, symbols = rule_of("""
        rule tear(n0: <a0>) when n0.pos.x > 0.5 and n0.a0.pos.x > 0.5 {
            left  { n0 -a2- n1:<a0> }
            right { n0 -a2- n0  n1 -a2- n1 } }""")
    g = grid(2, 1, size=(2.0, 1.0))
    report = apply_rule(g, rule, symbols)
    assert report.applied == 1  # only the interior edge x = 1 lies right of x = 0.5
    pos = g.dart_values("pos", np.arange(g.size))
    sewn = ~g.is_free(np.arange(g.size), 2)
    assert not sewn.any()
    assert np.allclose(pos[report.taken[0]][0], 1.0)


# ------------------------------------------------------------------------- selection


def test_once_applies_the_first_match(std2):
    g = grid(2, 2)
    report = apply_rule(g, "unsew_faces", std2, "once")
    assert report.applied == 1
    labels = grid(2, 2).cell_index((0,)).labels
    first = np.flatnonzero(~grid(2, 2).is_free(np.arange(32), 2))[0]
    assert report.taken.tolist() == [int(grid(2, 2).cell_index((0,)).reps[labels[first]])]


def test_at_darts_anchor_match_and_hook(std2):
    g = grid(1, 1, tri="right")
    m = match_all(g, plan_rule(std2.rules["split_edge"], 2))
    index = g.cell_index((2,))
    cand = int(np.flatnonzero(m.matched)[1])
    other = int(m.darts["n1"][m.first[cand]])  # in that match, but not in its hook orbit
    own = int(index.labels[other])             # the candidate whose hook orbit holds it
    by_match = apply_rule(g.copy(), "split_edge", std2, "at", at=[other])
    by_hook = apply_rule(g.copy(), "split_edge", std2, "at", at=[other], anchor="hook")
    # both candidates contain the dart and cover the same edge: the first one is taken
    assert by_match.taken.tolist() == [int(index.reps[min(cand, own)])]
    assert by_hook.taken.tolist() == [int(index.reps[own])]


def test_at_expression_selects_candidates_with_a_true_row(std2):
    from gmrules.rules.parser import parse as p

    expr = p("scene s { step { apply split_edge at n0.pos.x > 0.99 } }").decls[0] \
        .items[0].items[0].at
    g = grid(2, 1)  # x in {0, 0.5, 1}
    before = g.copy()
    report = apply_rule(g, "split_edge", std2, "at", at=expr)
    # the edges with an end at x = 1: the right side and the two horizontal edges there
    assert report.applied == 3
    assert np.all(before.dart_values("pos", report.taken)[:, 0] == 1.0)


def test_strict_at_raises_on_darts_in_no_match(std2):
    g = grid(2, 1)
    boundary = int(np.flatnonzero(g.is_free(np.arange(g.size), 2))[0])
    with pytest.raises(MatchError) as info:
        apply_rule(g, "unsew_faces", std2, "at", at=[boundary], strict=True)
    assert info.value.darts.tolist() == [boundary]
    assert apply_rule(g, "unsew_faces", std2, "at", at=[boundary]).applied == 0


def test_at_rejects_dead_darts(std2):
    g = grid(1, 1)
    with pytest.raises(MatchError):
        apply_rule(g, "split_edge", std2, "at", at=[g.size + 3])


def _with_a_removed_face(std2):
    """A 2x1 grid of right triangles whose first face (darts 0..5) was removed: darts 0..5
    are dead but inside the G-map's range."""
    g = grid(2, 1, tri="right")
    apply_rule(g, "unsew_faces", std2)
    apply_rule(g, "remove_face", std2, "at", at=[0])
    assert not g.alive[:6].any() and g.size > 6
    return g


@pytest.mark.parametrize("anchor", ["hook", "match"])
def test_at_rejects_in_range_dead_darts(std2, anchor):
    """A dead dart below the high-water mark is refused, and the G-map is left as it was
    (without the alive check, ``anchor="hook"`` selects candidate -1: the last edge)."""
    g = _with_a_removed_face(std2)
    before = g.copy()
    with pytest.raises(MatchError, match=r"not alive darts \[2\]"):
        apply_rule(g, "split_edge", std2, "at", at=[2], anchor=anchor)
    np.testing.assert_array_equal(g.alphas, before.alphas)
    assert g.n_darts == before.n_darts


def test_two_hooks_reject_in_range_dead_darts(std2):
    g = _with_a_removed_face(std2)
    rule, symbols = rule_of(SEW)
    with pytest.raises(MatchError, match="not alive"):
        apply_rule(g, rule, symbols, "at", at=[[2, 8]])


def _reference_greedy(m, chosen):
    taken, owned = [], set()
    rows_of = {}
    for r in np.flatnonzero(m.cand >= 0):
        rows_of.setdefault(int(m.cand[r]), []).append(r)
    for c in chosen:
        ds = {int(m.darts[n][r]) for n in m.plan.left for r in rows_of[int(c)]}
        if not ds & owned:
            taken.append(int(c))
            owned |= ds
    return taken


@pytest.mark.parametrize("rounds", [0, 1, matcher.MAX_ROUNDS])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_greedy_equals_the_sequential_definition(std2, monkeypatch, rounds, seed):
    monkeypatch.setattr(matcher, "MAX_ROUNDS", rounds)
    g = grid(4, 3, tri="alternate")
    g = relabel(g, np.random.default_rng(seed).permutation(g.darts()))
    m = match_all(g, plan_rule(std2.rules["edge_flip"], 2))
    chosen = np.flatnonzero(m.matched)
    assert greedy(m, chosen, g.size).tolist() == _reference_greedy(m, chosen)


# ------------------------------------------------------------------------ several hooks

SEW = """
rule sew_edges(n0: <a0>, n1: <a0>) {
    left  { n0 -a2- n0  n1 -a2- n1 }
    right { n0 -a2- n1 }
}
"""


def test_two_hooks_pair_rows_by_traversal(two_quads):
    rule, symbols = rule_of(SEW)
    g = make_polygons([4, 4])
    g.add_embedding("pos", "vec3", "vertex")
    report = apply_rule(g, rule, symbols, "at", at=[[0, 9]])
    assert report.applied == 1 and report.taken.tolist() == [[0, 9]]
    np.testing.assert_array_equal(g.alphas, two_quads.alphas)


def test_two_hooks_batch_and_overlap():
    rule, symbols = rule_of(SEW)
    g = make_polygons([4, 4, 4])
    g.add_embedding("pos", "vec3", "vertex")
    # (0, 9) and (8, 17) overlap in dart 8's edge: the first in dart order is taken
    report = apply_rule(g, rule, symbols, "at", at=[[8, 17], [0, 9], [2, 19]])
    assert report.matches == 3 and report.applied == 2
    assert report.taken.tolist() == [[0, 9], [2, 19]]
    assert g.is_valid()


def test_two_hooks_fail_when_walks_differ():
    rule, symbols = rule_of(SEW)
    g = make_polygons([4, 4])
    g.add_embedding("pos", "vec3", "vertex")
    g.unlink_alpha(8, 0)  # the walk from 8 has one dart, the walk from 0 two
    assert apply_rule(g, rule, symbols, "at", at=[[0, 8]]).matches == 0
    with pytest.raises(MatchError):
        apply_rule(g, rule, symbols)  # several hooks need tuples


def test_two_hooks_reject_dead_darts():
    rule, symbols = rule_of(SEW)
    g = make_polygons([4, 4])
    g.add_embedding("pos", "vec3", "vertex")
    with pytest.raises(MatchError):
        apply_rule(g, rule, symbols, "at", at=[[0, 99]])
