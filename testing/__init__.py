"""``gmrules.testing``: hypothesis strategies and assertions for users' own rule tests.

Example:
    >>> from hypothesis import given
    >>> from gmrules.testing import gmaps, assert_valid
    >>> @given(gmaps(dim=2))
    ... def test_my_mesh_operation(g):
    ...     assert_valid(g)

Rule checks, for a rule of your own file::

    from gmrules.engine import load_rules
    from gmrules.testing import check_rule

    symbols = load_rules("my_rules.rules")          # see gmrules.engine.load_rules
    check_rule("my_split", symbols, dim=2)          # stays valid, batch == sequential

Scene checks, for a rule applied while a scene of your own runs (its step has the
``apply``)::

    from gmrules.testing import assert_conserves, assert_rest_stays_at_rest

    assert_rest_stays_at_rest("cloth_at_rest.rules", "my_split", steps=5)
    assert_conserves("cloth_at_rest.rules", "my_split", "mass", steps=5)

See :mod:`gmrules.testing.strategies` for the strategies and :mod:`gmrules.testing.rules`
for the rule assertions, :mod:`gmrules.testing.scenes` for the scene checks.
"""

from gmrules.testing import rules as _rules
from gmrules.testing import scenes as _scenes
from gmrules.testing import strategies as _strategies
from gmrules.testing.rules import *  # noqa: F403
from gmrules.testing.scenes import *  # noqa: F403
from gmrules.testing.strategies import *  # noqa: F403 - re-export of the public testing API

__all__ = [*_strategies.__all__, *_rules.__all__, *_scenes.__all__]
