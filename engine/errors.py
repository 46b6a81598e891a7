"""Errors raised by the engine (G-map, meshes, rewriting, running scenes)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gmrules.rules.errors import GmrulesError

__all__ = [
    "CacheError",
    "CheckpointError",
    "DivergenceError",
    "GmrulesError",
    "GmrulesWarning",
    "InvalidGMapError",
    "MatchError",
    "MemoryBudgetError",
    "MeshError",
    "MeshWarning",
    "OutputError",
    "SceneError",
    "SewError",
    "SolverError",
    "StudyError",
    "ThreadsError",
]


def _preview(ids: Sequence[int] | np.ndarray | None, k: int = 8) -> str:
    if ids is None:
        return ""
    arr = np.asarray(ids).ravel()
    head = ", ".join(str(int(x)) for x in arr[:k])
    more = f", ... ({arr.size} in all)" if arr.size > k else ""
    return head + more


class InvalidGMapError(GmrulesError):
    """A G-map violates an involution or cycle condition.

    Attributes:
        darts: the offending darts (int array).
        condition: which condition failed, e.g. ``"alpha1 is not an involution"``.
    """

    def __init__(self, condition: str, darts: Sequence[int] | np.ndarray) -> None:
        self.condition = condition
        self.darts = np.asarray(darts, dtype=np.int64)
        super().__init__(f"invalid G-map: {condition} at darts {_preview(self.darts)}")


class SewError(GmrulesError):
    """Two orbits cannot be sewn (not free, or not isomorphic)."""


class MeshError(GmrulesError):
    """A mesh cannot be turned into a G-map, or a G-map into a mesh.

    Attributes:
        reason: a short stable code: ``"non-manifold"``, ``"degenerate"``, ``"nan"``,
            ``"overflow"`` (a length, area or volume beyond float64), ``"unsupported"``,
            ``"empty"``, ``"io"``, ``"spec"``.
        cells: indices of the offending cells (or points for ``"nan"``), if any.
    """

    def __init__(
        self, message: str, reason: str, cells: Sequence[int] | np.ndarray | None = None
    ) -> None:
        self.reason = reason
        self.cells = None if cells is None else np.asarray(cells, dtype=np.int64)
        super().__init__(message)


class MemoryBudgetError(GmrulesError):
    """A mesh or a rewrite round would need more memory than is allowed or available.

    Raised *before* anything is allocated.

    Attributes:
        what: what was to be built (``"grid:100000x100000"``, ``"round 12 of split_edge"``).
        darts: the estimated number of darts.
        needed: the estimated bytes.
        budget: the bytes allowed (``--max-memory``, else the available memory).
    """

    def __init__(self, message: str, what: str, darts: int, needed: int, budget: int) -> None:
        self.what, self.darts, self.needed, self.budget = what, darts, needed, budget
        super().__init__(message)


class GmrulesWarning(UserWarning):
    """Root of the warnings gmrules issues through :mod:`warnings` (the CLI prints them as
    ``gmrules: warning: ...``)."""


class MeshWarning(GmrulesWarning):
    """A mesh was accepted but changed on the way into a G-map.

    Attributes:
        reason: ``"non-manifold-vertex"`` (a point split into several vertices) or
            ``"dropped"`` (lower-dimensional cells ignored).
        items: the mesh points (``"non-manifold-vertex"``) or global cell indices
            (``"dropped"``) concerned, int64 array.
    """

    def __init__(self, message: str, reason: str, items: Sequence[int] | np.ndarray) -> None:
        self.reason = reason
        self.items = np.asarray(items, dtype=np.int64)
        super().__init__(message)


class MatchError(GmrulesError):
    """A rule application was asked for at darts that do not match it."""


class SceneError(GmrulesError):
    """A scene cannot be set up or run (bad mesh source, unknown rule, bad parameter)."""


class OutputError(GmrulesError):
    """A file a run or a command would write cannot be written there (an unknown format,
    a device or a folder in the way, a file gmrules did not write, a series another run
    holds).

    Attributes:
        path: the path concerned.
    """

    def __init__(self, message: str, path: str = "") -> None:
        self.path = path
        super().__init__(message)


class CheckpointError(SceneError):
    """A checkpoint cannot be read (corrupt, edited, of another format) or written.

    The message starts with ``checkpoint PATH:``.

    Attributes:
        path: the checkpoint file.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        super().__init__(f"checkpoint {path}: {problem}")


class DivergenceError(GmrulesError):
    """A simulation produced NaN/Inf or its energy blew up.

    Attributes:
        step: the step at which it was detected (0-based).
        rule: the rule (or embedding writer) that produced the bad value.
        embedding: the embedding holding bad values.
        cells: a few offending cell ids.
        last_good: path of the last good state written, if any.
        t: the simulated time at the start of that step, s (None if unknown).
    """

    def __init__(
        self,
        message: str,
        step: int,
        rule: str | None = None,
        embedding: str | None = None,
        cells: Sequence[int] | np.ndarray | None = None,
        last_good: str | None = None,
        t: float | None = None,
    ) -> None:
        self.step = step
        self.t = t
        self.rule = rule
        self.embedding = embedding
        self.cells = None if cells is None else np.asarray(cells, dtype=np.int64)
        self.last_good = last_good
        super().__init__(message)


class SolverError(DivergenceError):
    """The Newton solve of a Jacobian-based integrator (``static``, ``implicit_euler``)
    failed; like any divergence, the state at the start of the step is written.

    Attributes:
        reason: ``"singular"``, ``"no-free"``, ``"not-converged"``, ``"diverged"`` or
            ``"nonfinite"`` (:class:`gmrules.physics.solvers.SolveError`).
        iterations: the Newton iterations done in the failing step.
        residual: the last residual norm (N static, N·s implicit).
    """

    def __init__(self, message: str, step: int, rule: str, reason: str, iterations: int,
                 residual: float, t: float | None = None) -> None:
        self.reason = reason
        self.iterations = iterations
        self.residual = residual
        super().__init__(message, step, rule, "pos", np.empty(0, dtype=np.int64), t=t)


class CacheError(GmrulesError):
    """The kernel cache folder (``GMRULES_CACHE``) cannot be used.

    Attributes:
        path: the folder (or the file in the way).
    """

    def __init__(self, message: str, path: str) -> None:
        self.path = path
        super().__init__(message)


class ThreadsError(GmrulesError):
    """A thread count outside 1..the cores this process may use.

    Attributes:
        requested: the count asked for.
        available: the cores available.
    """

    def __init__(self, requested: int, available: int) -> None:
        self.requested, self.available = requested, available
        super().__init__(f"--threads {requested}: expected a count from 1 to {available} "
                         f"(the cores this process may use)")


class StudyError(GmrulesError):
    """A study of a scene (``gmrules bench``, ``gmrules sweep``, ``--integrator auto``) cannot
    be done as asked: a bad range, an unknown integrator, an unreachable cluster.

    The message ends with ``(hint: ...)`` when there is one.

    Attributes:
        hint: what to do instead, or None.
    """

    def __init__(self, message: str, hint: str | None = None) -> None:
        self.hint = hint
        super().__init__(f"{message} (hint: {hint})" if hint else message)
