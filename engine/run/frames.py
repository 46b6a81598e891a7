"""The frames a run writes: a time series (``.pvd``/``.xdmf``) or one file per frame."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.write import TimeSeriesWriter, write_mesh

__all__ = ["FrameOutput"]


class FrameOutput:
    """The run's frames: a time series (``.pvd``/``.xdmf``) or one file per frame."""

    def __init__(self, path: Path, write: tuple[str, ...], gmap: GMap) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        top = {1: "edge", 2: "face", 3: "volume"}[gmap.dim]
        vertex, cell = gmap.orbit_type("vertex"), gmap.orbit_type(top)
        self.point_data: list[str] = []
        self.cell_data: list[str] = []
        for name in write:
            if name == "pos":
                continue
            if name not in gmap.embeddings:
                raise SceneError(f"run ... write {name}: no embedding of that name")
            orbit = gmap.embeddings[name].orbit
            if orbit == vertex:
                self.point_data.append(name)
            elif orbit == cell:
                self.cell_data.append(name)
            else:
                raise SceneError(f"run ... write {name}: outputs take vertex or {top} "
                                 f"embeddings, and {name} is on {orbit}")
        self.series = TimeSeriesWriter(path) if path.suffix.lower() in (".pvd", ".xdmf",
                                                                          ".xmf") else None
        self.files: list[str] = []
        self.frames = 0
        self.last: tuple[float, str] | None = None

    def write(self, t: float, gmap: GMap) -> str:
        """Write one frame atomically; returns the file that holds it."""
        if self.series is not None:
            out = self.series.write(t, gmap, point_data=self.point_data,
                                    cell_data=self.cell_data)
            files = list(self.series.paths)
        else:
            frame = self.path.with_name(f"{self.path.stem}_{self.frames:06d}{self.path.suffix}")
            out = write_mesh(gmap, frame, point_data=self.point_data, cell_data=self.cell_data)
            files = [*self.files, str(out)]
        self.files = list(dict.fromkeys(files))
        self.frames += 1
        self.last = (t, str(out))
        return str(out)

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps so that a resumed run extends the same series."""
        s = self.series
        return {"frames": self.frames, "files": self.files,
                "last": list(self.last) if self.last else None,
                "series": None if s is None else s.state()}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue the series a checkpoint describes."""
        self.frames = int(state.get("frames", 0))
        self.files = list(state.get("files", []))
        last = state.get("last")
        self.last = (float(last[0]), str(last[1])) if last else None
        s, saved = self.series, state.get("series")
        if s is not None and saved:
            s.restore(saved)
