"""How to run a scene: :class:`RunOptions` and the defaults the run loop uses."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

from gmrules.engine.run.guard import ENERGY_FACTOR, ENERGY_WINDOW
from gmrules.engine.run.stability import AUTO_DT_FRACTION

__all__ = ["AUTO_DT_FRACTION", "FORMATS", "FUSE_MIN_STEPS", "STABILITY_GAP", "TIMED_EVERY",
           "RunOptions"]

FORMATS = ("xdmf", "pvd")
"""The formats ``RunOptions.format`` (``--format``) may name."""

FUSE_MIN_STEPS = 100
"""With ``fuse=None``, a run of this many steps or more runs its step fused."""

TIMED_EVERY = 100
"""A fused run times its items one by one on one step in this many (and on its first)."""

STABILITY_GAP = 100
"""Steps between two estimates of the stable time step made after rewrites, when the
Gershgorin bound on the touched rows (:mod:`gmrules.engine.run.stability_bound`, made after
every rewrite) cannot prove dt stable.  Such a rewrite re-estimates at once when the last
estimate is at least this many steps old; otherwise the estimate is owed, and made when it
is (the rewrites in between share it), or at the end of the run.  An estimate costs tens to
hundreds of steps (finite-difference Lanczos products of the force items), and tears come in
bursts.  On the shipped tearing cloth the bound proves dt at each of its 41 tearing steps
(steps 185 to 637), so no estimate follows the first.  The estimate only informs (a warning
when dt is above the limit); the energy guard stops a run that diverges, whenever it
does."""


@dataclass
class RunOptions:
    """How to run a scene.

    Attributes:
        steps: total number of steps (default: the scene's ``run N steps``); a resumed run
            continues up to it.
        dt: a time step in s, ``"auto"`` (0.9 of the stability limit) or None (``param dt``).
        backend: ``numba`` or ``numpy``.
        out_dir: folder for outputs (default: the scene file's folder).
        checkpoint: checkpoint file to write every ``checkpoint_every`` steps and at the end.
        checkpoint_every: steps between checkpoints (default: the output's K, else 100).
        resume: checkpoint file to continue from.
        progress: ``progress(steps_done, steps_total)`` after each step.
        on_warning: called with each warning as it happens.
        energy_factor: see :data:`ENERGY_FACTOR`.
        energy_window: see :data:`ENERGY_WINDOW`.
        fuse: run consecutive numba items of the step (and a single-stage integrator
            after them) as one fused function (:mod:`gmrules.engine.compile.fused_step`): True
            (compiled before the first fused step), False, or None: when the run has at
            least :data:`FUSE_MIN_STEPS` steps, with a function not compiled before
            compiled by a worker process while the run goes on item by item.
        overwrite: replace output and checkpoint files that gmrules did not write, and take
            over a series lock held by a run that seems alive (``--overwrite``).
        overrides: the ``-p`` values given (a resumed run refuses those that differ from
            its checkpoint).
        threads: numba's thread count for the run (1 ≤ threads ≤ the available cores);
            None: one thread on a G-map below
            :data:`~gmrules.engine.compile.threads.PARALLEL_MIN_DARTS` darts, else all.
        format: ``"xdmf"`` or ``"pvd"``: the output series' format, replacing the suffix
            of the scene's ``run ... -> "path"`` (``--format``); None: the path's own.
    """

    steps: int | None = None
    dt: float | str | None = None
    backend: str = "numba"
    out_dir: str | os.PathLike | None = None
    checkpoint: str | os.PathLike | None = None
    checkpoint_every: int | None = None
    resume: str | os.PathLike | None = None
    progress: Callable[[int, int], None] | None = None
    on_warning: Callable[[str], None] | None = None
    energy_factor: float = ENERGY_FACTOR
    energy_window: int = ENERGY_WINDOW
    fuse: bool | None = None
    overwrite: bool = False
    overrides: dict[str, float] = field(default_factory=dict)
    threads: int | None = None
    format: str | None = None
