"""The rewrite room: rule plans, the anchored matcher, the batch rewriter and ``apply``.

A topological rule (:mod:`gmrules.rules.ast`) becomes a :class:`~.plan.RulePlan`; the
:mod:`~.matcher` finds every match of it at once, :mod:`~.rewriter` rewrites all taken
matches in one batch and moves embedding values to the new cells, and :mod:`~.apply` is the
Python API over both.  Node expressions and guards are evaluated by the compile room's
kernels (:mod:`~.rule_eval`).

Example:
    >>> from gmrules.engine.mesh import grid
    >>> from gmrules.engine.rewrite import apply_named
    >>> g = grid(2, 1, tri="right")
    >>> apply_named(g, "std/topology2d", "split_edge").applied
    9
"""

from gmrules.engine.rewrite.apply import ApplyReport, apply_named, apply_rule, load_rules

__all__ = ["ApplyReport", "apply_named", "apply_rule", "load_rules"]
