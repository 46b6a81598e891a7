"""The vectorised rewriter against a slow plain-Python reference (tests/reference_rewriter.py):
every topological rule of the standard library, 2D and 3D, on random G-maps, compared on
the live darts, every alpha and every embedding value per dart."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.rewrite.apply import apply_rule, load_rules, prepare_embeddings
from gmrules.engine.rewrite.rule_eval import param_values
from gmrules.testing import gmaps
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.reference_rewriter import Dicts, apply_reference, dicts_of

STD = Path(__file__).resolve().parents[1] / "rules" / "std"
#: examples per rule: 20 rules × this stays well under a minute on a busy 2-core machine
EXAMPLES = 30


@cache
def _symbols(stem: str):
    return load_rules(f"std/{stem}")


def _std_rules() -> list[tuple[str, str]]:
    """(file stem, rule) for every topological rule of rules/std, each (dim, name) once."""
    out, seen = [], set()
    for path in sorted(STD.glob("*.rules")):
        symbols = _symbols(path.stem)
        for name in sorted(symbols.rules):
            if (symbols.dim, name) not in seen:
                seen.add((symbols.dim, name))
                out.append((path.stem, name))
    return out


RULES = _std_rules()


def test_every_std_topological_rule_is_compared() -> None:
    names = {f"{stem}.{rule}" for stem, rule in RULES}
    assert {"topology2d.split_edge", "topology2d.split_edge_tri", "topology2d.unsew_faces",
            "topology2d.remove_face",
            "topology2d.triangle_1to3", "topology2d.sierpinski", "flip2d.edge_flip",
            "sqrt3.sqrt3_split", "sqrt3.sqrt3_flip", "topology3d.unsew_volumes",
            "topology3d.remove_volume", "topology3d.split_edge", "topology3d.tet_1to4",
            "topology3d.split_edge_tet", "divide2d.divide_edge", "divide2d.divide_unsew",
            "divide3d.divide_edge", "divide3d.divide_unsew",
            "refine2d.refine_split_tri", "refine2d.red_green_split", "refine2d.refine_red",
            "refine2d.refine_blue", "refine2d.refine_green", "cut_sqrt3.cut_sqrt3_split",
            "cut_sqrt3.cut_sqrt3_flip", "refine3d.refine_tet"} <= names


def _randomize(g, rng: np.random.Generator) -> None:
    """Distinct random values where the strategy leaves constants (mat3 ``stress`` is the
    identity, declared embeddings their default), so that every moved value shows."""
    for name in g.embeddings:
        emb = g.embedding(name)
        n = g.count_cells(emb.orbit)
        if emb.type == "bool":
            g.set_values(name, rng.random(n) < 0.4)
        elif emb.type == "mat3":
            g.set_values(name, rng.uniform(-1, 1, (n, 3, 3)))
        elif emb.type == "float" and name != "weight":
            g.set_values(name, rng.uniform(-1, 1, n))


def _same_value(a: object, b: object) -> bool:
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(
            _same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and not isinstance(b, bool):
        # expressions (midpoints, means) may sum in another order: a few ulps at most
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    return a == b


def _assert_same(got: Dicts, want: Dicts) -> None:
    assert len(got.alive) == len(want.alive), "dart high-water marks differ"
    assert got.alive == want.alive, "live darts differ"
    live = [d for d, a in enumerate(want.alive) if a]
    for i in range(want.dim + 1):
        bad = [d for d in live if got.alpha[i][d] != want.alpha[i][d]]
        assert not bad, f"alpha{i} differs at darts {bad[:8]}"
    assert sorted(got.values) == sorted(want.values), "embeddings differ"
    for name, values in want.values.items():
        bad = [d for d in live if not _same_value(got.values[name][d], values[d])]
        assert not bad, (f"{name} differs at darts {bad[:8]}: engine "
                         f"{[got.values[name][d] for d in bad[:3]]}, reference "
                         f"{[values[d] for d in bad[:3]]}")


def _policies(symbols) -> dict[str, str]:
    """Each declared embedding's policy on new cells (``new ...``), for the reference."""
    return {name: info.policy for name, info in symbols.embeddings.items()}


#: parameters other than the declared ones, where the std default (or the random values of
#: ``_randomize``, in [-1, 1]) would leave a rule's guard false everywhere
PARAMS = {**{(stem, "cut_snap"): {"snap": 0.5} for stem in ("cut2d", "cut3d")},
          **{(stem, "cut_separate"): {"cut_tol": 0.9} for stem in ("cut2d", "cut3d")}}


@pytest.mark.parametrize("stem, rule", RULES, ids=[f"{s}.{r}" for s, r in RULES])
@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_batch_rewrite_equals_the_reference(stem: str, rule: str, data) -> None:
    symbols = _symbols(stem)
    g = data.draw(gmaps(dim=symbols.dim, max_cells=10), label="gmap")
    prepare_embeddings(g, rule, symbols)
    _randomize(g, np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed")))
    params = param_values(symbols, PARAMS.get((stem, rule)))
    want, applied = apply_reference(dicts_of(g), symbols.rules[rule], params,
                                    policies=_policies(symbols))
    report = apply_rule(g, rule, symbols, params=params)
    assert report.applied == applied
    _assert_same(dicts_of(g), want)


POLICIES_2D = """gmap 2
use "std/topology2d"
embedding pl_rest : vec3  on vertex new interpolate
embedding pl_temp : float on vertex = 5 new copy
embedding pl_tag  : int   on vertex = 4 new copy
embedding pl_dmg  : float on vertex = 3 new default
embedding pl_w    : float on <a0> = 2 new interpolate
embedding pl_hot  : float on <a1> new interpolate
embedding pl_e    : float on edge new interpolate

# the old edge of n0 holds m0 after the split: it keeps its value (only new cells follow a
# placement), though the placement mixes two other edges
rule split_skew(n0: <a2>) {
    left  { n0 -a0- n1:<a2> }
    right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 }
    m0 = mix(n0.a1, n1.a1, 0.25)
}
"""
PLACING_2D = ["split_edge", "split_edge_tri", "triangle_1to3", "sierpinski", "split_skew"]


@cache
def _policy_symbols():
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="policies"))
    (folder / "policies.rules").write_text(POLICIES_2D)
    return load_rules(folder / "policies.rules")


def _randomize_all(g, rng: np.random.Generator) -> None:
    """Distinct random values in every embedding, vec3 and int included."""
    for name in g.embeddings:
        emb = g.embedding(name)
        n = g.count_cells(emb.orbit)
        shape = {"vec3": (n, 3), "mat3": (n, 3, 3)}.get(emb.type, (n,))
        if emb.type == "bool":
            g.set_values(name, rng.random(n) < 0.4)
        elif emb.type == "int":
            g.set_values(name, rng.integers(-50, 50, n))
        elif name != "weight":
            g.set_values(name, rng.uniform(-1, 1, shape))


@pytest.mark.parametrize("rule", PLACING_2D)
@settings(max_examples=EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_placements_follow_every_policy_as_the_reference_does(rule: str, data) -> None:
    symbols = _policy_symbols()
    g = data.draw(gmaps(dim=2, max_cells=10), label="gmap")
    for name, info in symbols.embeddings.items():
        if name not in g.embeddings:
            g.add_embedding(name, info.type, info.orbit)
    _randomize_all(g, np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed")))
    want, applied = apply_reference(dicts_of(g), symbols.rules[rule],
                                    params=dict(param_values(symbols)),
                                    policies=_policies(symbols))
    report = apply_rule(g, rule, symbols)
    assert report.applied == applied
    _assert_same(dicts_of(g), want)
