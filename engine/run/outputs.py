"""Where a run's files go: its frames, its checkpoints, the last good state, and resume.

Nothing already written is lost (DESIGN.md §4.4): frames and checkpoints are written
atomically (:mod:`gmrules.engine.mesh.write`, :mod:`gmrules.engine.run.checkpoint`), and a
diverging run writes the state at the start of the failing step as a last frame.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from gmrules.engine.errors import DivergenceError, OutputError, SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.files import check_target, no_nul, stale_temporaries
from gmrules.engine.mesh.formats import check_output_path
from gmrules.engine.mesh.lock import SeriesLock
from gmrules.engine.run.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from gmrules.engine.run.frames import FrameOutput
from gmrules.engine.run.options import FORMATS, RunOptions
from gmrules.engine.run.report import RunReport
from gmrules.engine.run.scene import SceneSetup, format_param

__all__ = ["Outputs", "resume"]


class Outputs:
    """The files of one run; the paths they were written to go into ``report``.

    Every path is checked when the run is set up, before any work (:meth:`__init__`): the
    output's format, NUL bytes, a folder or a device in the way, outputs outside ``--out``
    (when it is given, outputs stay inside it).  While the run goes on it holds a lock on
    its series and on its checkpoint (:class:`~gmrules.engine.mesh.lock.SeriesLock`).

    Args:
        setup: the scene.
        options: its ``out_dir``, ``checkpoint`` and ``overwrite``.
        report: the run's report (``outputs``, ``checkpoints``); may be set after.

    Raises:
        OutputError: a path that cannot be written to.
    """

    def __init__(self, setup: SceneSetup, options: RunOptions,
                 report: RunReport | None = None) -> None:
        self.setup = setup
        self.opt = options
        self.report = report or RunReport(setup.name)
        self.frames: FrameOutput | None = None
        self._locks: list[SeriesLock] = []
        if options.out_dir is not None:
            no_nul(options.out_dir, "--out")
        self.path = self._series_path()
        self.checkpoint_path = None
        if options.checkpoint is not None:
            self.checkpoint_path = os.path.abspath(no_nul(options.checkpoint, "checkpoint"))
            check_target(self.checkpoint_path, "checkpoint", options.overwrite)

    @property
    def folder(self) -> Path:
        """``--out``, else the scene file's folder."""
        return Path(self.opt.out_dir) if self.opt.out_dir is not None else self.setup.folder

    def _series_path(self) -> Path | None:
        """The checked, absolute path of the scene's output (``run ... -> "path"``)."""
        run = self.setup.run
        if run is None or run.path is None:
            return None
        what = "run ... ->"
        rel = Path(check_output_path(run.path, what, series=True))
        if self.opt.format is not None:
            rel = _with_format(rel, self.opt.format)
        path = Path(os.path.normpath(os.path.abspath(rel if rel.is_absolute()
                                                     else self.folder / rel)))
        if self.opt.out_dir is not None:
            out = os.path.normpath(os.path.abspath(self.opt.out_dir))
            if os.path.commonpath([out, str(path)]) != out:
                raise OutputError(f"{what} {run.path!r} ({path}) is outside --out {out}; "
                                  "when --out is given, outputs stay inside it: use a path "
                                  "relative to it without '..'", str(path))
        check_target(str(path), "output", self.opt.overwrite)
        return path

    def _series(self) -> Path | None:
        """The output's path, None when the scene's run writes none (now)."""
        run = self.setup.run
        return None if run is None or run.path is None else self.path

    def lock(self, warn: Callable[[str], None]) -> None:
        """Take the locks of the series and the checkpoint, and remove the temporary files
        an interrupted run left for them.

        Raises:
            OutputError: another run holds one of them.
        """
        for path in (self._series(), self.checkpoint_path):
            if path is None or any(lk.file == SeriesLock(str(path)).file for lk in self._locks):
                continue
            os.makedirs(os.path.dirname(str(path)), exist_ok=True)
            lk = SeriesLock(str(path))
            lk.acquire(force=self.opt.overwrite)
            self._locks.append(lk)
            if lk.taken_over:
                warn(f"took over the lock {lk.file} of {lk.taken_over}, which no longer runs")
            stale = stale_temporaries(str(path), frames=path == self.path)
            for tmp in stale:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            if stale:
                warn(f"removed {len(stale)} temporary file(s) an interrupted run left beside "
                     f"{path}")

    def close(self) -> None:
        """Release the locks."""
        for lk in self._locks:
            lk.release()
        self._locks = []

    def open(self, gmap: GMap, state: Mapping[str, Any] | None = None) -> None:
        """Open the scene's output series (``run ... -> "path"``); ``state`` continues the
        series a checkpoint describes (its earlier frames brought here if it was written
        elsewhere)."""
        run = self.setup.run
        if self._series() is None or run is None:
            return
        assert self.path is not None
        self.frames = FrameOutput(self.path, tuple(run.write), gmap, self.opt.overwrite)
        if state:
            self.frames.restore(state)
            self.report.outputs = list(self.frames.files)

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

                folder = Path(os.path.abspath(self.folder))
                folder.mkdir(parents=True, exist_ok=True)
                path = str(write_mesh(good, folder / f"{self.setup.name}_last_good.vtu",
                                      point_data=[], cell_data=[],
                                      overwrite=self.opt.overwrite,
                                      data=sorted(set(kept) - {"pos"})))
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
        if self.checkpoint_path is None:
            return
        state = {"energy": energy, "rng": None,
                 "output": self.frames.state() if self.frames is not None else None}
        ckpt = Checkpoint(gmap, step, t, dt, params, self.setup.name, self.setup.source_hash,
                          state)
        path = save_checkpoint(self.checkpoint_path, ckpt, self.opt.overwrite)
        if path not in self.report.checkpoints:
            self.report.checkpoints.append(path)


def _with_format(path: Path, fmt: object) -> Path:
    """``path`` with the suffix of ``--format`` ``fmt``.

    Raises:
        OutputError: ``fmt`` is not one of :data:`~gmrules.engine.run.options.FORMATS`.
    """
    if fmt not in FORMATS:
        raise OutputError(f"--format {fmt!r}: the output formats are {' and '.join(FORMATS)} "
                          "(time series ParaView opens)", str(path))
    return path.with_suffix(f".{fmt}")


def resume(path: Any, setup: SceneSetup, options: RunOptions, total: int,
           warn: Callable[[str], None]) -> Checkpoint:
    """Load the checkpoint to resume ``setup`` from, to step ``total``; warns when the
    scene's files or parameters changed since it was written.

    Raises:
        CheckpointError: a checkpoint that cannot be read (see :func:`load_checkpoint`).
        SceneError: the checkpoint is of another scene, or an option conflicts with it
            (``--dt``, ``--steps`` below its step, a ``-p`` value that differs from its).
    """
    ckpt = load_checkpoint(path)
    if ckpt.scene != setup.name:
        raise SceneError(f"the checkpoint {path} is of scene '{ckpt.scene}', "
                         f"not '{setup.name}'")
    _conflicts(path, ckpt, options, total)
    if ckpt.source_hash != setup.source_hash:
        warn(f"the scene's files changed since the checkpoint {path} was written")
    changed = sorted(k for k, v in setup.params.items()
                     if k != "dt" and k in ckpt.params and ckpt.params[k] != v)
    if changed:
        warn(f"parameters {', '.join(changed)} differ from the checkpoint's; "
             "the checkpoint's values are used")
    return ckpt


def _conflicts(path: Any, ckpt: Checkpoint, options: RunOptions, total: int) -> None:
    """Options of a resumed run that contradict its checkpoint are errors."""
    where = f"the checkpoint {path}"
    if options.dt == "auto" or (options.dt is not None and float(options.dt) != ckpt.dt):
        raise SceneError(f"--dt {options.dt} conflicts with {where}: a resumed run keeps its "
                         f"time step dt = {ckpt.dt:.6g} s; drop --dt, or run from the start")
    if total < ckpt.step:
        raise SceneError(f"{where} is at step {ckpt.step}, past the run's last step {total}; "
                         f"give --steps above {ckpt.step}")
    given = options.overrides
    bad = sorted(k for k, v in given.items() if k in ckpt.params and ckpt.params[k] != v)
    if bad:
        values = ", ".join(f"{k} = {format_param(ckpt.params[k])}" for k in bad)
        raise SceneError(f"-p {', '.join(bad)} conflicts with {where}, which holds {values}; "
                         "a resumed run keeps its parameters: drop -p, or run from the start")
