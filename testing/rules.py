"""Property helpers for testing topological rules (part of ``gmrules.testing``).

Each helper applies a rule to a copy of a G-map and asserts one property, raising
``AssertionError`` (or :class:`~gmrules.engine.errors.InvalidGMapError`, which names the
offending darts) when it fails:

- :func:`assert_keeps_valid`: the result is a valid G-map and every embedding has one value
  per orbit;
- :func:`assert_batch_equals_sequential`: applying the rule in one batch gives the same
  darts, alphas, alive mask and embedding values as applying its taken matches one after
  the other in the same order;
- :func:`assert_preserves_euler`: the Euler characteristic changes by a given amount (0 for
  a subdivision).

:func:`check_rule` runs them on random G-maps drawn by :func:`gmrules.testing.strategies.gmaps`::

    from gmrules.engine.rewrite.apply import load_rules
    from gmrules.testing.rules import check_rule

    def test_my_refinement():
        symbols = load_rules("my_rules.rules")
        check_rule("refine", symbols, dim=2, euler=0)
"""

from __future__ import annotations

from collections.abc import Callable

from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite.apply import ApplyReport, apply_rule, prepare_embeddings
from gmrules.rules import ast
from gmrules.rules.symbols import Symbols
from gmrules.testing.strategies import assert_gmaps_equal, assert_valid, gmaps
from hypothesis import HealthCheck, given, settings

__all__ = ["assert_batch_equals_sequential", "assert_keeps_valid", "assert_preserves_euler",
           "check_rule", "sequential"]

RuleLike = ast.Rule | str


def assert_keeps_valid(rule: RuleLike, gmap: GMap, symbols: Symbols | None = None,
                       mode: str = "all", **kw: object) -> tuple[GMap, ApplyReport]:
    """Apply ``rule`` to a copy of ``gmap`` and assert the result is valid.

    Returns:
        (the rewritten copy, the report).
    """
    g = gmap.copy()
    report = apply_rule(g, rule, symbols, mode, **kw)  # type: ignore[arg-type]
    assert_valid(g)
    return g, report


def sequential(rule: RuleLike, gmap: GMap, taken: object, symbols: Symbols | None = None,
               params: dict[str, float] | None = None) -> GMap:
    """A copy of ``gmap`` with ``rule`` applied at each taken match in turn.

    Args:
        taken: the ``taken`` of an :class:`ApplyReport`: one representative hook dart per
            match (or one tuple per match for a rule with several hooks).

    Raises:
        MatchError: if a match no longer applies when its turn comes.
    """
    g = gmap.copy()
    prepare_embeddings(g, rule, symbols, params=params)
    for t in taken:  # type: ignore[attr-defined]
        report = apply_rule(g, rule, symbols, "at", at=t, params=params, anchor="hook",
                            strict=True)
        assert report.applied == 1, f"the match at {t} applied {report.applied} times"
    return g


def assert_batch_equals_sequential(rule: RuleLike, gmap: GMap, symbols: Symbols | None = None,
                                   mode: str = "all", at: object = None,
                                   params: dict[str, float] | None = None) -> ApplyReport:
    """Assert that batch application equals the sequential application of its matches.

    Compares alive darts, alphas and every embedding's value at every dart.

    Returns:
        the batch report.
    """
    batch = gmap.copy()
    report = apply_rule(batch, rule, symbols, mode, at, params)
    seq = sequential(rule, gmap, report.taken, symbols, params)
    assert batch.size == seq.size, f"{batch.size} dart slots in batch, {seq.size} in sequence"
    assert_gmaps_equal(batch, seq)
    return report


def assert_preserves_euler(rule: RuleLike, gmap: GMap, symbols: Symbols | None = None,
                           change: int = 0, mode: str = "all", **kw: object) -> ApplyReport:
    """Assert that the Euler characteristic changes by ``change`` (0: preserved)."""
    g = gmap.copy()
    before = g.euler_characteristic()
    report = apply_rule(g, rule, symbols, mode, **kw)  # type: ignore[arg-type]
    after = g.euler_characteristic()
    assert after - before == change, (
        f"Euler characteristic {before} -> {after} after {report.applied} applications")
    return report


def check_rule(rule: RuleLike, symbols: Symbols | None = None, *, dim: int,
               euler: int | None = None, max_examples: int = 25, max_cells: int = 12,
               prepare: Callable[[GMap], None] | None = None) -> None:
    """Run the property helpers on random G-maps of dimension ``dim``.

    Args:
        rule: the rule or its name in ``symbols``.
        symbols: the program's declarations.
        dim: dimension of the G-maps drawn.
        euler: if given, the change of the Euler characteristic per application.
        max_examples: hypothesis examples.
        max_cells: size of the G-maps drawn (top cells).
        prepare: called on each drawn G-map first (to add embeddings the rule reads).
    """

    @settings(max_examples=max_examples, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(gmaps(dim=dim, max_cells=max_cells))
    def run(g: GMap) -> None:
        if prepare is not None:
            prepare(g)
        _, report = assert_keeps_valid(rule, g, symbols)
        assert_batch_equals_sequential(rule, g, symbols)
        if euler is not None:
            assert_preserves_euler(rule, g, symbols, change=euler * report.applied)

    run()
