"""The HTML a notebook shows for a G-map (:meth:`GMap._repr_html_`): a table of its darts,
cells and embeddings, and a preview of its edges when matplotlib is installed and the map
is small (:data:`PREVIEW_MAX_DARTS`)."""

from __future__ import annotations

import base64
import html
import importlib.util
import io
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gmrules.engine.gmap.gmap import GMap

__all__ = ["PREVIEW_MAX_DARTS", "gmap_html"]

PREVIEW_MAX_DARTS = 200_000
"""Above this many darts the preview image is left out (drawing costs O(edges))."""

_NAMES = ("vertices", "edges", "faces", "volumes")


def _row(*cells: object, head: bool = False) -> str:
    tag = "th" if head else "td"
    return "<tr>" + "".join(f"<{tag}>{html.escape(str(c))}</{tag}>" for c in cells) + "</tr>"


def _range(values: np.ndarray) -> str:
    if values.size == 0:
        return ""
    v = values.astype(np.float64)
    return f"{np.nanmin(v):.4g} … {np.nanmax(v):.4g}"


def gmap_html(g: GMap) -> str:
    """The table (and the preview image, see the module docstring) of ``g``."""
    cells = g.n_cells()
    rows = [_row("darts", g.n_darts)]
    rows += [_row(_NAMES[i], c) for i, c in cells.items()]
    rows.append(_row("components", g.n_components()))
    emb = [_row("embedding", "type", "orbit", "cells", "range", head=True)]
    for name, e in g.embeddings.items():
        vals = g.values(name)
        emb.append(_row(name, e.type, g.orbit_name(e.orbit), len(vals), _range(vals)))
    table = (f"<table><caption>{g.dim}-G-map</caption>{''.join(rows)}</table>"
             f"<table>{''.join(emb)}</table>")
    return f"<div>{table}{_preview(g)}</div>"


def _preview(g: GMap) -> str:
    """An ``<img>`` of the edges projected on (x, y), or "" (no matplotlib, no ``pos``, or
    more than :data:`PREVIEW_MAX_DARTS` darts)."""
    if g.n_darts > PREVIEW_MAX_DARTS or "pos" not in g.embeddings \
            or g.embeddings["pos"].orbit != g.orbit_type("vertex") \
            or importlib.util.find_spec("matplotlib") is None:
        return ""
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    reps = g.cell_index("edge").reps
    ends = np.stack([g.dart_values("pos", reps), g.dart_values("pos", g.alphas[0, reps])],
                    axis=1)[:, :, :2]
    fig = Figure(figsize=(3, 3), dpi=80)  # no pyplot: the notebook's backend is left alone
    ax = fig.add_subplot()
    ax.add_collection(LineCollection(ends, linewidths=0.5, colors="k"))
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    data = base64.b64encode(buf.getvalue()).decode()
    return f'<img alt="edges (x, y)" src="data:image/png;base64,{data}"/>'
