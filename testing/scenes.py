"""Assertions on running scenes whose step rewrites the topology (part of ``gmrules.testing``).

A topological rule applied while a simulation runs must keep the mechanics consistent: the
cells it creates get positions, rest positions, velocities, masses and springs such that
nothing happens that would not have happened without the rewrite.  These helpers run a
scene of your own, step by step, and check that after **every** step:

- :func:`assert_rest_stays_at_rest`: a body at rest stays at rest (no NaN/Inf in any float
  embedding, max |vel| ≤ ``tol`` m/s) and the G-map is valid;
- :func:`assert_conserves`: the total ``"mass"`` (Σ vertex ``mass``, kg) or the linear
  ``"momentum"`` (Σ ``mass``·``vel``, kg·m/s) keeps its value after ``init``, and the G-map
  is valid.

The scene is the path of a ``.rules`` file with one scene (or ``scene=`` naming one) whose
``step`` block contains ``apply RULE`` (in any mode): the helper does not add it, it checks
that it is there and that the rule was applied at least once during the run, since a
property of a rule that never rewrote anything has not been tested.  The scene's ``run N
steps`` gives the number of steps unless ``steps`` is passed; its outputs, if any, are
written to a temporary folder that is removed afterwards::

    from gmrules.testing import assert_conserves, assert_rest_stays_at_rest

    def test_my_refinement_keeps_the_cloth_still():
        assert_rest_stays_at_rest("cloth_at_rest.rules", "my_split", steps=5)
        assert_conserves("cloth_at_rest.rules", "my_split", "mass", steps=5)

Each failure is an ``AssertionError`` naming the property, the step (1 is the first step's
end) and the vertices (ids of the G-map's vertex index at that step) where it fails.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from gmrules.engine.errors import DivergenceError, InvalidGMapError
from gmrules.engine.gmap import GMap
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner
from gmrules.engine.run.scene import SceneSetup, setup_scene
from gmrules.rules import ast
from gmrules.testing.strategies import assert_valid

__all__ = ["SceneRun", "assert_conserves", "assert_rest_stays_at_rest", "run_checked"]

MAX_SHOWN = 8
"""At most this many cells are named in a failure message."""

Quantity = Literal["mass", "momentum"]


@dataclass
class SceneRun:
    """What :func:`run_checked` ran.

    Attributes:
        runner: the finished run (``runner.gmap`` is the final G-map, ``runner.report`` the
            report).
        applied: how many times the rule was applied in all.
        steps: the number of steps run.
    """

    runner: Runner
    applied: int
    steps: int


class _CheckedRunner(Runner):
    """A runner that checks the state after init (the reference the properties compare
    with) before the first step."""

    def __init__(self, setup: SceneSetup, options: RunOptions,
                 after_init: Callable[[GMap], None]) -> None:
        super().__init__(setup, options)
        self._after_init = after_init

    def _start(self, total: int) -> None:
        super()._start(total)
        _check_valid(self.gmap, "after init")
        _check_finite(self.gmap, "after init")
        self._after_init(self.gmap)


def _applies(items: tuple[ast.StepItem, ...], rule: str) -> bool:
    return any(a.rule == rule for i in items for a in ast.applies_of(i))


def _shown(cells: np.ndarray) -> str:
    more = f" ({cells.size} in all)" if cells.size > MAX_SHOWN else ""
    return f"{cells[:MAX_SHOWN].tolist()}{more}"


def _check_finite(g: GMap, where: str) -> None:
    for name, emb in g.embeddings.items():
        values = np.asarray(emb.values)
        if not np.issubdtype(values.dtype, np.floating):
            continue
        bad = ~np.isfinite(values)
        if bad.ndim > 1:
            bad = bad.any(axis=tuple(range(1, bad.ndim)))
        if bad.any():
            raise AssertionError(f"{where}: {name} holds NaN/Inf at cells "
                                 f"{_shown(np.flatnonzero(bad))} (orbit {emb.orbit})")


def _check_valid(g: GMap, where: str) -> None:
    try:
        assert_valid(g)
    except InvalidGMapError as exc:
        raise AssertionError(f"{where}: the G-map is not valid: {exc}") from exc
    except AssertionError as exc:
        raise AssertionError(f"{where}: {exc}") from exc


def run_checked(scene: str | os.PathLike[str], rule: str,
                check: Callable[[GMap, int], None], *, steps: int | None = None,
                backend: str = "numpy", scene_name: str | None = None,
                overrides: dict[str, float] | None = None) -> SceneRun:
    """Run ``scene`` and call ``check(gmap, step)`` after init (step 0) and after every step.

    Also asserts, after every step, that the G-map is valid and that no float embedding holds
    NaN/Inf (a NaN the run's own guard finds is reported the same way), and at the end that
    ``rule`` was applied at least once.

    Args:
        scene: path of the ``.rules`` file; its step must contain ``apply rule``.
        rule: the topological rule's name.
        check: raises ``AssertionError`` when its property fails.
        steps: steps to run (default: the scene's ``run N steps``).
        backend: ``"numpy"`` (the reference) or ``"numba"``.
        scene_name: the scene, when the file has several.
        overrides: parameter values (as ``-p``).

    Raises:
        AssertionError: a property failed (the message names the step and the cells), the
            step has no ``apply rule``, or the rule was never applied.
    """
    setup: SceneSetup = setup_scene(scene, scene_name, overrides)
    if not _applies(setup.step, rule):
        raise AssertionError(f"scene {setup.name} of {scene} has no 'apply {rule}' in its "
                             "step: add it, so that the rule rewrites the G-map while it runs")
    with tempfile.TemporaryDirectory(prefix="gmrules-scene-") as out:
        calls: list[int] = []

        def progress(done: int, total: int) -> None:
            where = f"after step {done} of {total} (apply {rule})"
            _check_valid(runner.gmap, where)
            _check_finite(runner.gmap, where)
            check(runner.gmap, done)
            calls.append(done)

        options = RunOptions(steps=steps, backend=backend, out_dir=out, fuse=False,
                             progress=progress)
        runner = _CheckedRunner(setup, options, lambda g: check(g, 0))
        try:
            runner.run()
        except DivergenceError as exc:
            # the run's own guard (NaN/Inf, energy blow-up); its step is 0-based
            raise AssertionError(f"during step {exc.step + 1} (apply {rule}): {exc}") from exc
    applied = runner.report.rules[rule].applied if rule in runner.report.rules else 0
    if applied == 0:
        raise AssertionError(f"apply {rule} was never applied in {len(calls)} steps of scene "
                             f"{setup.name}: its left graph (or guard) matched nothing, so "
                             "the property was not tested")
    return SceneRun(runner, applied, len(calls))


def _speed(g: GMap) -> np.ndarray:
    return np.linalg.norm(np.asarray(g.values("vel"), dtype=np.float64), axis=1)


def assert_rest_stays_at_rest(scene: str | os.PathLike[str], rule: str, *,
                              steps: int | None = None, tol: float = 1e-9,
                              backend: str = "numpy", scene_name: str | None = None
                              ) -> SceneRun:
    """Assert that a body at rest, refined or torn by ``rule`` while it runs, does not move.

    The scene must start at rest (its init gives every vertex the velocity 0, and the rest
    state equals the positions) with **no external force** (no gravity, no fixed vertex
    pulled out of place): then every internal force is zero, and any motion comes from a
    rewrite that gave its new cells an inconsistent ``rest``, spring, mass or ``vel``.

    Asserted after init and after every step: no NaN/Inf in any float embedding, max over
    vertices of |vel| ≤ ``tol`` (m/s), the G-map valid; at the end, ``rule`` applied at least
    once.

    Returns:
        the run (:class:`SceneRun`).

    Raises:
        AssertionError: naming the property, the step and the vertices.
    """

    def check(g: GMap, step: int) -> None:
        speed = _speed(g)
        fast = np.flatnonzero(speed > tol)
        if fast.size:
            raise AssertionError(
                f"after step {step} (apply {rule}): the body at rest moves: max |vel| = "
                f"{speed.max():.3g} m/s > {tol:.3g} m/s at vertices {_shown(fast)}")

    return run_checked(scene, rule, check, steps=steps, backend=backend,
                       scene_name=scene_name)


def _momentum(g: GMap) -> tuple[np.ndarray, float]:
    """(Σ m v in kg·m/s, Σ m |v| in kg·m/s) over the vertices."""
    m = np.asarray(g.values("mass"), dtype=np.float64)
    v = np.asarray(g.values("vel"), dtype=np.float64)
    return (m[:, None] * v).sum(axis=0), float((np.abs(m) * np.linalg.norm(v, axis=1)).sum())


def assert_conserves(scene: str | os.PathLike[str], rule: str, quantity: Quantity, *,
                     steps: int | None = None, rtol: float = 1e-12, atol: float = 1e-12,
                     backend: str = "numpy", scene_name: str | None = None) -> SceneRun:
    """Assert that ``quantity`` keeps its value after init through a run that applies ``rule``.

    - ``"mass"``: M = Σ vertex ``mass`` (kg); asserted |M(n) − M(0)| ≤ ``rtol``·|M(0)|.
    - ``"momentum"``: P = Σ ``mass``·``vel`` over the vertices (kg·m/s, a vector); asserted
      |P(n) − P(0)| ≤ ``rtol``·S, S = max(S(0), S(n)) with S = Σ mass·|vel| (the scale of
      the momenta that cancel in P), or ≤ ``atol`` (kg·m/s) when S = 0 (at rest).  The
      scene must have no external force and no fixed vertex (a fixed vertex is held by an
      external force): then only internal forces act, which cancel in pairs, and a rewrite
      must not create or destroy momentum.  Note that a split conserves P exactly only
      where the velocity is affine over the touched cells (a uniform translation, a
      rigid motion): an interpolated velocity and re-lumped masses move momentum between
      vertices otherwise.

    Also asserted after init and every step: no NaN/Inf, the G-map valid; at the end, ``rule``
    applied at least once.

    Returns:
        the run (:class:`SceneRun`).

    Raises:
        AssertionError: naming the quantity, its values and the step.
        ValueError: an unknown ``quantity``.
    """
    if quantity not in ("mass", "momentum"):
        raise ValueError(f"quantity must be 'mass' or 'momentum', got {quantity!r}")
    start: dict[str, object] = {}

    def check_mass(g: GMap, step: int) -> None:
        total = float(np.asarray(g.values("mass"), dtype=np.float64).sum())
        m0 = start.setdefault("m", total)
        assert isinstance(m0, float)
        if abs(total - m0) > rtol * abs(m0):
            raise AssertionError(
                f"after step {step} (apply {rule}): mass is not conserved: Σ mass = "
                f"{total!r} kg, {m0!r} kg after init (relative change "
                f"{abs(total - m0) / abs(m0):.3g} > {rtol:.3g})")

    def check_momentum(g: GMap, step: int) -> None:
        if step == 0 and np.any(np.asarray(g.values("fixed"), dtype=bool)):
            raise AssertionError("the scene fixes vertices: their reactions are external "
                                 "forces, so momentum is not conserved; remove the 'fix'")
        p, scale = _momentum(g)
        p0, s0 = start.setdefault("p", (p, scale))  # type: ignore[misc]
        s = max(s0, scale)
        tol = rtol * s if s > 0 else atol
        diff = float(np.linalg.norm(p - p0))
        if diff > tol:
            raise AssertionError(
                f"after step {step} (apply {rule}): momentum is not conserved: Σ m v = "
                f"{p.tolist()} kg·m/s, {np.asarray(p0).tolist()} after init (|change| "
                f"{diff:.3g} > {tol:.3g}, Σ m|v| = {s:.3g} kg·m/s)")

    check = check_mass if quantity == "mass" else check_momentum
    return run_checked(scene, rule, check, steps=steps, backend=backend,
                       scene_name=scene_name)
