"""``apply r at EXPR`` and guards that read only the hook's own embeddings (or the terms of
a guard ``c1 and c2`` that do) are evaluated before matching
(:data:`gmrules.engine.rewrite.apply.PREFILTER`): the same matches are taken, in the same
order, with the same dart ids, as when every candidate is matched first."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite import apply as apply_mod
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run.at_test import AT_PREFIX
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner, setup_scene
from gmrules.rules import ast
from gmrules.rules.parser import parse
from gmrules.rules.reads import reads_only_own

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

RULES = """gmap 2
use "std/topology2d"
embedding strain : float on <a0>
param cut = 0.5
rule tear_if(n0: <a0>) when n0.strain > cut {
    left  { n0 -a2- n1:<a0> }
    right { n0 -a2- n0  n1 -a2- n1 }
}
rule tear_partly(n0: <a0>) when n0.strain > cut and n0.a2.strain > 0.1 {
    left  { n0 -a2- n1:<a0> }
    right { n0 -a2- n0  n1 -a2- n1 }
}
rule split_if(n0: <a2>) when n0.strain > cut and n0.pos.x > 0.3 {
    left  { n0 -a0- n1:<a2> }
    right { n0:<a2> -a0- m0:<a2> -a1- m1:<a2> -a0- n1:<a2> }
    m0.pos = (n0.pos + n1.pos) / 2
}
"""


def expr(text: str) -> ast.Expr:
    return parse(f"gmap 2\nscene sc {{ fix {text} }}").decls[-1].items[0].expr


@pytest.fixture(scope="module")
def symbols(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("rules") / "tear.rules"
    path.write_text(RULES)
    return load_rules(path)


@pytest.mark.parametrize(("text", "own"), [
    ("n0.strain > 0.25", True),
    ("n0.pos.y > 0.5 and norm(n0.pos) < cut", True),
    ("cut > 0", True),
    ("n1.strain > 0.25", False),
    ("n0.a2.strain > 0.25", False),
    ("n0.strain > n1.strain", False),
    ("sum(n0.<a0,a1>.strain) > 1", False),
])
def test_reads_only_own(text: str, own: bool) -> None:
    assert reads_only_own(expr(text), "n0", ("n0", "n1"), ("strain", "pos")) is own


def _random_gmap(seed: int) -> GMap:
    """A triangle or quad grid with some edges already unsewn and random strains."""
    rng = np.random.default_rng(seed)
    g = grid(int(rng.integers(2, 7)), int(rng.integers(2, 7)),
             tri=("alternate", "right", None)[seed % 3])
    g.add_embedding("strain", "float", (0,))
    darts = g.darts()
    torn = rng.choice(darts, size=max(1, darts.size // 10), replace=False)
    apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at", at=torn, anchor="hook")
    cells = g.cell_index((0,)).count
    g.set_values("strain", rng.uniform(0.0, 1.0, cells) ** 3)
    return g


def _both(g: GMap, monkeypatch: pytest.MonkeyPatch, *args, **kw):
    """(report, G-map) with the pre-filter on, then off."""
    out = []
    for on in (True, False):
        monkeypatch.setattr(apply_mod, "PREFILTER", on)
        h = g.copy()
        out.append((apply_rule(h, *args, **kw), h))
    return out


def _same(a: tuple, b: tuple) -> None:
    (ra, ga), (rb, gb) = a, b
    assert (ra.matches, ra.applied, ra.candidates) == (rb.matches, rb.applied, rb.candidates)
    np.testing.assert_array_equal(ra.taken, rb.taken)
    np.testing.assert_array_equal(ga.alphas, gb.alphas)
    for name in gb.embeddings:
        np.testing.assert_array_equal(ga.values(name), gb.values(name))
    for orbit, cells in rb.touched.items():
        np.testing.assert_array_equal(ra.touched[orbit], cells)
    assert ga.is_valid()


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize(("rule", "at"), [
    ("unsew_faces", "n0.strain > 0.3"),
    ("split_edge", "n0.strain > 0.4"),         # a0-orbits on the two sides of an edge
    ("tear_if", None),                         # the guard alone
    ("tear_if", "n0.strain < 0.9"),
    ("split_if", "n0.pos.y < 0.7"),            # a creating rule: same new dart ids
    ("unsew_faces", "n0.strain > 0.3 and n0.a2.strain > 0.1"),  # full path both times
    ("tear_partly", None),                     # the guard's own term first, then all of it
    ("tear_partly", "n0.strain < 0.9"),
])
def test_prefilter_takes_the_same_matches(seed: int, rule: str, at: str | None, symbols,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    g = _random_gmap(seed)
    at_expr = None if at is None else expr(at)
    on, off = _both(g, monkeypatch, rule, symbols, "at" if at else "all", at_expr)
    _same(on, off)
    assert on[0].tried <= off[0].tried == off[0].candidates
    if rule == "tear_partly":
        assert on[0].tried < off[0].tried


def test_prefilter_with_once_and_nothing_selected(symbols, monkeypatch) -> None:
    g = _random_gmap(3)
    on, off = _both(g, monkeypatch, "unsew_faces", symbols, "once", expr("n0.strain > 0.2"))
    _same(on, off)
    assert on[0].applied == 1
    on, off = _both(g, monkeypatch, "unsew_faces", symbols, "at", expr("n0.strain > 2"))
    _same(on, off)
    assert on[0].tried == 0 and on[0].matches == 0 and off[0].tried == off[0].candidates


def test_matches_count_the_candidates_at_selected(symbols, monkeypatch) -> None:
    g = grid(3, 3, tri="alternate")
    g.add_embedding("strain", "float", (0,))
    values = np.zeros(g.cell_index((0,)).count)
    values[:5] = 1.0
    g.set_values("strain", values)
    sewn = g.alphas[2][g.cell_index((0,)).reps[:5]] != g.cell_index((0,)).reps[:5]
    everywhere = apply_rule(g.copy(), "unsew_faces", symbols).matches
    for on in (True, False):
        monkeypatch.setattr(apply_mod, "PREFILTER", on)
        report = apply_rule(g.copy(), "unsew_faces", symbols, "at", expr("n0.strain > 0.5"))
        assert report.matches == int(sewn.sum()) < everywhere
        assert 0 < report.applied <= report.matches
        assert report.tried == (5 if on else report.candidates)


def _cloth_state(tmp_path: Path, prefilter: bool, monkeypatch, fuse: bool = False) -> GMap:
    monkeypatch.setattr(apply_mod, "PREFILTER", prefilter)
    setup = setup_scene(EXAMPLES / "tearing_cloth.rules")
    warnings: list[str] = []
    runner = Runner(setup, RunOptions(out_dir=tmp_path / f"{prefilter}{fuse}", steps=400,
                                      fuse=fuse, on_warning=warnings.append))
    report = runner.run()
    assert report.rules["unsew_faces"].applied > 0
    # torn edges stay over-stretched: `at` selects them, they no longer match, but the
    # rule's left graph matches elsewhere, so no "matched nothing" warning
    assert not [w for w in warnings if "matched nothing" in w]
    return runner.gmap


@pytest.mark.parametrize("fuse", [False, True], ids=["unfused", "fused"])
def test_tearing_cloth_is_bit_identical_without_the_prefilter(tmp_path: Path, monkeypatch,
                                                              fuse: bool) -> None:
    """With the pre-filter, ``at`` is a kernel of the step (fused with ``spring_strain``
    when the step is fused) writing the hidden ``at:unsew_faces``; without it, ``at`` is
    evaluated after matching every candidate.  Same tears, same state, bit for bit."""
    on = _cloth_state(tmp_path, True, monkeypatch, fuse)
    off = _cloth_state(tmp_path, False, monkeypatch)
    np.testing.assert_array_equal(on.alphas, off.alphas)
    assert sorted(on.embeddings) == sorted([*off.embeddings, f"{AT_PREFIX}unsew_faces"])
    for name in off.embeddings:
        np.testing.assert_array_equal(on.values(name), off.values(name))


def _counting(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count the candidates handed to the matcher, per call."""
    calls: list[int] = []
    real = apply_mod.match_candidates

    def counted(gmap, plan, chosen):
        calls.append(int(np.count_nonzero(chosen)))
        return real(gmap, plan, chosen)

    monkeypatch.setattr(apply_mod, "match_candidates", counted)
    return calls


def test_candidates_that_failed_are_not_matched_again_at_the_same_topology(
        symbols, monkeypatch: pytest.MonkeyPatch) -> None:
    """A torn edge stays over-stretched: `at` selects it every step, its left graph (an
    a2-sewn edge) cannot match, and it is matched once per topology version, not per call."""
    g = grid(3, 3, tri="alternate")
    g.add_embedding("strain", "float", (0,))
    idx = g.cell_index((0,))
    boundary = np.flatnonzero(g.alphas[2][idx.reps] == idx.reps)[:3]
    values = np.zeros(idx.count)
    values[boundary] = 1.0  # selected by `at`, yet a boundary edge has nothing to unsew
    g.set_values("strain", values)
    calls = _counting(monkeypatch)
    at = expr("n0.strain > 0.5")
    first = apply_rule(g, "unsew_faces", symbols, "at", at)
    again = apply_rule(g, "unsew_faces", symbols, "at", at)
    assert first.applied == again.applied == 0
    assert calls == [3]
    assert (first.tried, again.tried) == (3, 0)


def test_a_topology_change_forgets_the_failed_candidates(symbols,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    g = grid(3, 3, tri="alternate")
    g.add_embedding("strain", "float", (0,))
    idx = g.cell_index((0,))
    inner = np.flatnonzero(g.alphas[2][idx.reps] != idx.reps)
    values = np.zeros(idx.count)
    values[inner[0]] = 1.0
    g.set_values("strain", values)
    at = expr("n0.strain > 0.5")
    assert apply_rule(g, "unsew_faces", symbols, "at", at).applied == 1  # now a boundary
    calls = _counting(monkeypatch)
    assert apply_rule(g, "unsew_faces", symbols, "at", at).applied == 0
    assert len(calls) == 1
    assert apply_rule(g, "unsew_faces", symbols, "at", at).applied == 0
    assert len(calls) == 1  # remembered
    other = g.cell_index((0,)).reps[inner[1]]  # any topology change: unsew another edge
    assert apply_rule(g, "unsew_faces", symbols, "at", at=np.array([other]),
                      anchor="hook").applied == 1
    calls.clear()
    apply_rule(g, "unsew_faces", symbols, "at", at)
    assert len(calls) == 1  # matched again: the version moved


def _adaptive_state(tmp_path: Path, prefilter: bool, monkeypatch, fuse: bool):
    monkeypatch.setattr(apply_mod, "PREFILTER", prefilter)
    setup = setup_scene(EXAMPLES / "adaptive_cloth.rules",
                        overrides={"n": 8, "adapt_every": 20})
    runner = Runner(setup, RunOptions(out_dir=tmp_path / f"a{prefilter}{fuse}", steps=700,
                                      fuse=fuse))
    report = runner.run()
    return runner, report


@pytest.mark.parametrize("fuse", [False, True], ids=["unfused", "fused"])
def test_every_at_of_a_program_is_tested_in_the_step(tmp_path: Path, monkeypatch,
                                                     fuse: bool) -> None:
    """``apply { collapse_edge_tri at …; …; refine_edge_tri at … }``: each of the four
    ``at`` is a kernel of the step (the k-th writes ``at:<rule>#k``), evaluated before the
    program; once a collapse has rewritten the G-map, the later rules evaluate theirs on the
    G-map it left.  Same collapses and splits, same state, bit for bit, as evaluating every
    ``at`` in the rewriter; and the idle steps make no rewriter call."""
    from gmrules.engine.run import bridge

    calls: list[str] = []
    real = bridge.apply_topological

    def counted(gmap, rule, *a, **k):
        calls.append(rule.name)
        return real(gmap, rule, *a, **k)

    monkeypatch.setattr(bridge, "apply_topological", counted)
    on, rep_on = _adaptive_state(tmp_path, True, monkeypatch, fuse)
    tested = len(calls)
    calls.clear()
    off, rep_off = _adaptive_state(tmp_path, False, monkeypatch, False)
    hidden = [f"{AT_PREFIX}collapse_edge_tri", f"{AT_PREFIX}collapse_edge_tri_boundary#1",
              f"{AT_PREFIX}collapse_edge_tri_mixed#2", f"{AT_PREFIX}refine_edge_tri#3"]
    assert sorted(on.gmap.embeddings) == sorted([*off.gmap.embeddings, *hidden])
    for rule in ("collapse_edge_tri", "collapse_edge_tri_mixed", "refine_edge_tri"):
        assert rep_on.rules[rule].applied == rep_off.rules[rule].applied > 0, rule
    np.testing.assert_array_equal(on.gmap.alphas, off.gmap.alphas)
    for name in off.gmap.embeddings:
        np.testing.assert_array_equal(on.gmap.values(name), off.gmap.values(name))
    assert len(calls) == 4 * 700  # without the tests: every rule, every step
    assert tested <= 4 * 700 / 20  # with them: only on the adapting steps (every 20th)


def test_a_selection_of_known_failures_makes_no_rewriter_call(tmp_path: Path,
                                                              monkeypatch) -> None:
    """The tearing cloth: once an edge has torn it stays over-stretched, so `at` selects it
    at every later step, but it cannot match again until the topology changes.  The step
    then calls the rewriter only when a selected candidate is new (at most once per tear
    and per step after one), not at every step whose `at` selects something."""
    from gmrules.engine.run import bridge

    calls: list[int] = []
    selecting: list[int] = []
    real = bridge.apply_topological

    def counted(gmap, rule, *a, **k):
        calls.append(1)
        return real(gmap, rule, *a, **k)

    monkeypatch.setattr(bridge, "apply_topological", counted)
    setup = setup_scene(EXAMPLES / "tearing_cloth.rules")
    runner = Runner(setup, RunOptions(out_dir=tmp_path, steps=1000, fuse=False,
                                      progress=lambda done, total: selecting.append(
                                          int(runner.gmap.values(f"{AT_PREFIX}unsew_faces")
                                              .any()))))
    report = runner.run()
    torn = report.rules["unsew_faces"].applied
    assert torn > 0 and sum(selecting) > 200
    assert len(calls) <= 3 * torn < sum(selecting)
