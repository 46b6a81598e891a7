"""The output formats gmrules writes, checked from a path before any work starts."""

from __future__ import annotations

import importlib.util
import os

from gmrules.engine.errors import OutputError
from gmrules.engine.mesh.files import no_nul

__all__ = ["JBA_SUFFIX", "SERIES_SUFFIXES", "check_output_path", "mesh_suffixes"]

JBA_SUFFIX = ".jba"
"""Suffix of a Jerboa G-map file (:mod:`~gmrules.engine.mesh.jba`), written as one file."""

SERIES_SUFFIXES = (".pvd", ".xdmf", ".xmf")
"""Suffixes of a time series (:class:`~gmrules.engine.mesh.write.TimeSeriesWriter`)."""


def mesh_suffixes() -> list[str]:
    """The file suffixes meshio writes (sorted), e.g. ``.vtu``, ``.obj``, ``.vol.gz``."""
    import meshio
    from meshio._helpers import _writer_map

    return sorted(ext for ext, types in meshio.extension_to_filetypes.items()
                  if any(t in _writer_map for t in types))


def _suffix(name: str) -> str:
    lower = name.lower()
    known = [s for s in (*mesh_suffixes(), *SERIES_SUFFIXES) if lower.endswith(s)]
    return max(known, key=len) if known else os.path.splitext(lower)[1]


def check_output_path(path: str | os.PathLike, what: str, series: bool) -> str:
    """Check that ``path`` names a file in a format gmrules writes; returns it as text.

    Args:
        path: the output path.
        what: how the user gave it, for the message (``-o``, ``run ... -> "x"``).
        series: ``.pvd``/``.xdmf`` are time series (``gmrules run``); else a single
            ``.xdmf`` file needs h5py.

    Raises:
        OutputError: a NUL byte, no file name, or a suffix meshio does not write.
    """
    text = no_nul(path, what)
    name = os.path.basename(text)
    named = not (text == "" or name in ("", ".", "..") or text.endswith(("/", os.sep)))
    if series and named and name.lower().endswith(tuple(SERIES_SUFFIXES)):
        return text  # a time series: no need for meshio's list of formats (50 ms to import)
    writable = mesh_suffixes()
    formats = (f"use {'.pvd or .xdmf (time series) or ' if series else '.jba (Jerboa) or '}"
               f"one of the formats meshio writes: {', '.join(writable)}")
    if text == "" or name in ("", ".", "..") or text.endswith(("/", os.sep)):
        raise OutputError(f"{what} {text!r} has no file name; give a file such as "
                          f"out/frames{'.pvd' if series else '.vtu'} (the format comes from "
                          f"the suffix: {formats})", text)
    suffix = _suffix(name)
    if suffix in SERIES_SUFFIXES and series:
        return text
    if suffix == JBA_SUFFIX and not series:
        return text
    if suffix not in writable and suffix != ".pvd":
        got = f"suffix {suffix!r}" if suffix else "no suffix"
        raise OutputError(f"{what} {text!r} has {got}, which is not a format gmrules "
                          f"writes; {formats}", text)
    if suffix == ".pvd":
        raise OutputError(f"{what} {text!r}: a .pvd file is a time series, which only "
                          "'gmrules run' writes; write a single .vtu file here", text)
    if suffix in (".xdmf", ".xmf") and importlib.util.find_spec("h5py") is None:
        raise OutputError(f"{what} {text!r}: a single XDMF file needs h5py (pip install "
                          "'gmrules[xdmf]'); write .vtu instead", text)
    return text
