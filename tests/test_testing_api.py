"""``gmrules.testing`` as a user imports it: strategies and rule checks."""

from __future__ import annotations

from gmrules.engine.rewrite.apply import load_rules
from gmrules.testing import assert_valid, check_rule, gmaps
from hypothesis import given, settings


@settings(max_examples=20, deadline=None)
@given(gmaps(dim=2, max_cells=8))
def test_drawn_gmaps_are_valid(g) -> None:  # type: ignore[no-untyped-def]
    assert_valid(g)


def test_a_user_rule_file_is_checked(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "my_rules.rules"
    path.write_text('use "std/topology2d"\n')
    symbols = load_rules(str(path))
    check_rule("split_edge", symbols, dim=2, max_examples=10, max_cells=6)

