"""Where a run's files go: its frames, its checkpoints, the last good state, and resume.

Nothing already written is lost (DESIGN.md §4.4): frames and checkpoints are written
atomically (:mod:`gmrules.engine.mesh.write`, :mod:`gmrules.engine.run.checkpoint`), and a
diverging run writes the state at the start of the failing step as a last frame.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from gmrules.engine.errors import DivergenceError, SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.run.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from gmrules.engine.run.frames import FrameOutput
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.report import RunReport
from gmrules.engine.run.scene import SceneSetup

__all__ = ["Outputs", "resume"]


class Outputs:
    """The files of one run; the paths they were written to go into ``report``.

    Args:
        setup: the scene.
        options: its ``out_dir`` and ``checkpoint``.
        report: the run's report (``outputs``, ``checkpoints``).
    """

    def __init__(self, setup: SceneSetup, options: RunOptions, report: RunReport) -> None:
        self.setup = setup
        self.opt = options
        self.report = report
        self.frames: FrameOutput | None = None

    @property
    def folder(self) -> Path:
        """``--out``, else the scene file's folder."""
        return Path(self.opt.out_dir) if self.opt.out_dir is not None else self.setup.folder

    def open(self, gmap: GMap, state: Mapping[str, Any] | None = None) -> None:
        """Open the scene's output series (``run ... -> "path"``); ``state`` continues the
        series a checkpoint describes."""
        run = self.setup.run
        if run is None or run.path is None:
            return
        rel = Path(run.path)
        path = rel if rel.is_absolute() else self.folder / rel
        self.frames = FrameOutput(path, tuple(run.write), gmap)
        if state:
            self.frames.restore(state)

    def write_frame(self, t: float, gmap: GMap) -> None:
        """Write the frame at simulated time ``t`` (s), if the scene has an output."""
        if self.frames is not None:
            self.frames.write(t, gmap)
            self.report.outputs = list(self.frames.files)

    def write_last_good(self, exc: DivergenceError, good: GMap, t: float,
                        kept: tuple[str, ...]) -> None:
        """Write ``good`` (the state at ``t``, s) and say where in ``exc``'s message.

        Into the series when there is one (unless its last frame is that state already),
        else as ``<scene>_last_good.vtu`` with the ``kept`` embeddings.  A failure to write
        is added to the message: the divergence stays the error to report.
        """
        try:
            if self.frames is not None:
                if self.frames.last is not None and self.frames.last[0] == t:
                    path = self.frames.last[1]
                else:
                    path = self.frames.write(t, good)
                self.report.outputs = list(self.frames.files)
            else:
                from gmrules.engine.mesh.write import write_mesh

                folder = self.folder
                folder.mkdir(parents=True, exist_ok=True)
                point_data = sorted(set(kept) - {"pos"})
                path = str(write_mesh(good, folder / f"{self.setup.name}_last_good.vtu",
                                      point_data=point_data, cell_data=[]))
                self.report.outputs.append(path)
        except Exception as err:  # the divergence is the error to report; note the failure
            exc.args = (f"{exc.args[0]} (writing the last good state failed: {err})",)
            return
        exc.last_good = path
        exc.args = (f"{exc.args[0]}\nlast good state (step {exc.step}, t = {t:.4g} s) "
                    f"written to {path}",)

    def checkpoint(self, gmap: GMap, step: int, t: float, dt: float,
                   params: dict[str, float], energy: dict[str, Any]) -> None:
        """Write the run's state to ``--checkpoint`` (if given)."""
        if self.opt.checkpoint is None:
            return
        state = {"energy": energy, "rng": None,
                 "output": self.frames.state() if self.frames is not None else None}
        ckpt = Checkpoint(gmap, step, t, dt, params, self.setup.name, self.setup.source_hash,
                          state)
        path = save_checkpoint(self.opt.checkpoint, ckpt)
        if path not in self.report.checkpoints:
            self.report.checkpoints.append(path)


def resume(path: Any, setup: SceneSetup, warn: Callable[[str], None]) -> Checkpoint:
    """Load the checkpoint to resume ``setup`` from; warns when the scene's files or
    parameters changed since it was written.

    Raises:
        SceneError: the checkpoint is of another scene.
    """
    ckpt = load_checkpoint(path)
    if ckpt.scene != setup.name:
        raise SceneError(f"the checkpoint {path} is of scene '{ckpt.scene}', "
                         f"not '{setup.name}'")
    if ckpt.source_hash != setup.source_hash:
        warn(f"the scene's files changed since the checkpoint {path} was written")
    changed = sorted(k for k, v in setup.params.items()
                     if k != "dt" and k in ckpt.params and ckpt.params[k] != v)
    if changed:
        warn(f"parameters {', '.join(changed)} differ from the checkpoint's; "
             "the checkpoint's values are used")
    return ckpt
