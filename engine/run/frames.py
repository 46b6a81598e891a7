"""The frames a run writes: a time series (``.pvd``/``.xdmf``) or one file per frame."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.formats import SERIES_SUFFIXES
from gmrules.engine.mesh.write import TimeSeriesWriter, link_or_copy, write_mesh

__all__ = ["FrameOutput"]


class FrameOutput:
    """The run's frames: a time series (``.pvd``/``.xdmf``) or one file per frame.

    Args:
        path: the series or the frames' name pattern (made absolute).
        write: the embeddings to write besides ``pos``.
        gmap: the G-map (for the embeddings' orbits).
        overwrite: replace files that gmrules did not write.
    """

    def __init__(self, path: Path, write: tuple[str, ...], gmap: GMap,
                 overwrite: bool = False) -> None:
        path = Path(os.path.abspath(path))
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.overwrite = overwrite
        for name in write:
            if name not in gmap.embeddings:
                raise SceneError(f"run ... write {name}: no embedding of that name")
        #: every orbit is written (gmrules.rules.outputs); points and cells in id order
        self.data = [n for n in write if n != "pos"]
        self.series = TimeSeriesWriter(path, overwrite) \
            if path.suffix.lower() in SERIES_SUFFIXES else None
        self.files: list[str] = []
        self.frames = 0
        self.last: tuple[float, str] | None = None

    def write(self, t: float, gmap: GMap) -> str:
        """Write one frame atomically; returns the file that holds it."""
        if self.series is not None:
            out = self.series.write(t, gmap, point_data=[], cell_data=[], data=self.data)
            files = list(self.series.paths)
        else:
            frame = self.path.with_name(f"{self.path.stem}_{self.frames:06d}{self.path.suffix}")
            out = write_mesh(gmap, frame, point_data=[], cell_data=[],
                             overwrite=self.overwrite, data=self.data)
            files = [*self.files, str(out)]
        self.files = list(dict.fromkeys(files))
        self.frames += 1
        self.last = (t, str(out))
        return str(out)

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps so that a resumed run extends the same series."""
        s = self.series
        return {"frames": self.frames, "files": self.files, "path": str(self.path),
                "last": list(self.last) if self.last else None,
                "series": None if s is None else s.state()}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue the series a checkpoint describes.  When it was written elsewhere (a
        resume into another ``--out``), its earlier frames are linked or copied here, so
        that this series is complete on its own.

        Raises:
            OutputError: an earlier frame is missing.
            MeshError: ``"io"``: a file cannot be written.
        """
        self.frames = int(state.get("frames", 0))
        earlier = _earlier_path(state, self.path)
        here = str(self.path.parent)
        s, saved = self.series, state.get("series")
        if s is not None and saved:
            s.restore(saved)
            s.paths = [_moved(p, here) for p in s.paths]
            self.files = s.adopt(earlier)
        else:
            self.files = [_moved(p, here) for p in state.get("files", [])]
            for old, new in zip(state.get("files", []), self.files, strict=True):
                link_or_copy(os.path.join(os.path.dirname(earlier), os.path.basename(old)),
                             new, self.overwrite)
        last = state.get("last")
        self.last = (float(last[0]), _moved(str(last[1]), here)) if last else None


def _moved(path: str, folder: str) -> str:
    """``path``'s file, in ``folder``."""
    return os.path.join(folder, os.path.basename(path))


def _earlier_path(state: Mapping[str, Any], path: Path) -> str:
    """Where the series of ``state`` was (absolute); checkpoints written before the state
    held its ``path`` give it through their files' folder."""
    if state.get("path"):
        return os.path.abspath(str(state["path"]))
    files = list(state.get("files", []))
    folder = os.path.dirname(os.path.abspath(files[0])) if files else str(path.parent)
    return os.path.join(folder, path.name)
