"""The state at the start of the current step, kept for the last good frame of a run."""

from __future__ import annotations

import numpy as np
from gmrules.engine.compile.fused_step import FusedStep
from gmrules.engine.gmap import GMap

__all__ = ["LastGood"]


class LastGood:
    """The state at the start of the current step.

    Only what the last good frame writes is kept: ``names`` (the output's embeddings and
    ``pos``; ``pos`` and ``vel`` without an output), copied into buffers allocated once.  A
    step that may rewrite the topology keeps a copy of the G-map instead (its live darts
    only, renumbered in their order: ``GMap.copy(live=True)``, neither the dead darts a
    removal leaves nor the spare capacity a growing mesh keeps, and of the embeddings only
    ``names``), copied whole when the topology changed since the last copy, else only its
    ``names`` values refreshed.  A fused step may keep the
    ``names`` values itself (the loop that first writes them copies them just before): then
    :meth:`kept_by` replaces :meth:`take`, and a rewriting step copies the G-map only at the
    first step after a topology change (a step where nothing was rewritten copies nothing).

    Args:
        names: the embeddings to keep.
        whole: keep a whole copy of the G-map (the step may rewrite it).
    """

    def __init__(self, names: tuple[str, ...], whole: bool) -> None:
        self.names = names
        self.whole = whole
        self.buffers: dict[str, np.ndarray] = {}
        self.copy: GMap | None = None
        self._fused: FusedStep | None = None

    def take(self, g: GMap) -> None:
        """Keep the state of ``g`` now."""
        self._fused = None
        if self.whole:
            if not self._refresh(g):
                self.copy = g.copy(live=True, embeddings=self.names)
            return
        for name in self.names:
            values = g.values(name)
            buf = self.buffers.get(name)
            if buf is None or buf.shape != values.shape:
                buf = self.buffers[name] = np.empty_like(values)
            np.copyto(buf, values)

    def _refresh(self, g: GMap) -> bool:
        """Copy the ``names`` values of ``g`` into the kept copy if it has ``g``'s topology
        (:meth:`_current`); False if a whole copy is needed."""
        c = self.copy
        if c is None or not self._current(g):
            return False
        # each embedding at the copy's version, so that its values line up with ``g``'s
        pairs = [(c.embedding(n) if n in c.embeddings else None, g.values(n))
                 for n in self.names]
        if any(e is None or e.values.shape != v.shape for e, v in pairs):
            return False
        for e, v in pairs:
            np.copyto(e.values, v)  # type: ignore[union-attr]
        return True

    def kept_by(self, program: FusedStep, g: GMap) -> None:
        """This step's state is the one ``program`` keeps (its ``keep`` is :attr:`names`);
        with :attr:`whole`, the kept copy of ``g`` is made again first if the topology
        changed since it was made (its ``names`` values are then ``program``'s)."""
        if self.whole and not self._current(g):
            self.copy = g.copy(live=True, embeddings=self.names)
        self._fused = program

    def _current(self, g: GMap) -> bool:
        """Whether the kept copy has ``g``'s topology: the same version and as many darts
        (the copy's are ``g``'s live darts, renumbered)."""
        c = self.copy
        return c is not None and c.version == g.version and c.size == g.n_darts

    def gmap(self, live: GMap) -> GMap:
        """A G-map holding the kept state: a copy of ``live`` (which may hold NaN) with the
        kept values, or the kept whole copy."""
        if self.copy is not None:
            if self._fused is not None:  # the fused run kept this step's values
                for name, buf in self._fused.kept.items():
                    self.copy.set_values(name, buf)
            return self.copy
        g = live.copy()
        buffers = self._fused.kept if self._fused is not None else self.buffers
        for name, buf in buffers.items():
            g.set_values(name, buf)
        return g
