"""Reading frames back: a ``.pvd`` series (its frames and their times) or one ``.vtu`` file.

The frames are those :class:`~gmrules.engine.mesh.write.TimeSeriesWriter` writes (or any
PVD index of VTU files).  :func:`series_frames` lists them, :func:`select_frames` picks a
slice (``a:b:k``, Python's slice rules over the frame numbers), and :func:`read_frame` reads
one with meshio.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import meshio
from gmrules.engine.errors import MeshError

__all__ = ["Frame", "frames_slice", "read_frame", "select_frames", "series_frames"]

MAX_INDEX_BYTES = 64 << 20
"""A ``.pvd`` index larger than this is refused, bytes (an entry is ~90 bytes: this is some
700,000 frames)."""


@dataclass(frozen=True)
class Frame:
    """One frame of a series.

    Attributes:
        path: the ``.vtu`` file (absolute).
        t: its simulated time, s (None for a lone ``.vtu``, which holds no time).
        index: its number in the series (0 for a lone file).
    """

    path: str
    t: float | None
    index: int = 0


def series_frames(path: str | os.PathLike) -> list[Frame]:
    """The frames of ``path``: a ``.pvd`` index (in its order) or a single ``.vtu`` file.

    Raises:
        OSError: ``path`` cannot be read (missing, a folder...).
        MeshError: ``"spec"`` for another kind of file, ``"io"`` for an index that is not
            a PVD collection or names no frame.
    """
    text = os.fspath(path)
    lower = text.lower()
    if lower.endswith(".vtu"):
        _readable(text)
        return [Frame(os.path.abspath(text), None)]
    if not lower.endswith(".pvd"):
        raise MeshError(f"{text}: expected a .pvd series or a .vtu frame", reason="spec")
    _readable(text)
    if os.path.getsize(text) > MAX_INDEX_BYTES:
        raise MeshError(f"{text}: a .pvd index of more than {MAX_INDEX_BYTES >> 20} MiB "
                        "is refused", reason="io")
    try:
        root = ET.parse(text).getroot()
    except ET.ParseError as exc:
        raise MeshError(f"{text}: not a PVD index ({exc})", reason="io") from None
    folder = os.path.dirname(os.path.abspath(text))
    frames = [_frame(text, folder, i, e) for i, e in enumerate(root.iter("DataSet"))]
    if root.tag != "VTKFile" or not frames:
        raise MeshError(f"{text}: a PVD index names its frames in <DataSet file=...> entries; "
                        "this one names none", reason="io")
    return frames


def _readable(path: str) -> None:
    if os.path.isdir(path):
        raise IsADirectoryError(21, "is a folder, not a frame or a series", path)
    with open(path, "rb"):
        pass


def _frame(index_path: str, folder: str, i: int, entry: ET.Element) -> Frame:
    file = entry.get("file")
    if not file:
        raise MeshError(f"{index_path}: <DataSet> entry {i} has no file", reason="io")
    try:
        t = float(entry.get("timestep", "nan"))
    except ValueError:
        raise MeshError(f"{index_path}: <DataSet> entry {i} has timestep "
                        f"{entry.get('timestep')!r}, not a number", reason="io") from None
    return Frame(os.path.join(folder, file), t if t == t else None, i)


def frames_slice(text: str) -> slice:
    """``a:b:k`` (each part optional, Python's slice rules; a lone ``i`` is frame i) as a
    slice.

    Raises:
        ValueError: not of that form, or ``k`` is 0.
    """
    parts = text.split(":")
    if len(parts) > 3 or not all(p.strip().lstrip("-").isdigit() for p in parts if p.strip()):
        raise ValueError(f"expected a:b:k (integers, each optional), got {text!r}")
    nums = [int(p) if p.strip() else None for p in parts]
    if len(nums) == 1:
        if nums[0] is None:
            raise ValueError("expected a:b:k, got an empty string")
        i = nums[0]
        return slice(i, i + 1 if i != -1 else None)
    if len(nums) == 3 and nums[2] == 0:
        raise ValueError(f"the step k of {text!r} is 0")
    return slice(*nums)


def select_frames(frames: list[Frame], spec: slice | None) -> list[Frame]:
    """The frames ``spec`` selects (all of them for None).

    Raises:
        MeshError: ``"spec"`` when it selects none.
    """
    chosen = frames if spec is None else frames[spec]
    if not chosen:
        raise MeshError(f"--frames {_show(spec)} selects no frame of the {len(frames)} "
                        f"(numbers 0 to {len(frames) - 1})", reason="spec")
    return chosen


def _show(s: slice | None) -> str:
    if s is None:
        return ":"
    parts = ["" if v is None else str(v) for v in (s.start, s.stop, s.step)]
    return ":".join(parts[:2] if s.step is None else parts)


def read_frame(frame: Frame) -> meshio.Mesh:
    """The mesh of one frame.

    Raises:
        OSError: the file cannot be opened.
        MeshError: ``"io"`` for a file meshio cannot read as VTU.
    """
    _readable(frame.path)
    try:
        return meshio.read(frame.path, file_format="vtu")
    except OSError:
        raise
    except Exception as exc:  # meshio raises ReadError, ValueError, KeyError... on bad input
        raise MeshError(f"{frame.path}: cannot be read as a VTU frame ({exc})",
                        reason="io") from None
