"""Pictures of frames without ParaView: a PNG of one frame, a GIF over several (matplotlib,
the optional ``plot`` extra, drawn headless with the Agg back end).

A frame (:mod:`gmrules.engine.mesh.series`) becomes a :class:`~gmrules.engine.mesh.surface.
Surface` (polygons, the boundary faces of volumes, segments), projected orthographically
along the view (:data:`VIEWS`) and drawn back to front (painter's order by mean depth) as
one ``PolyCollection``, each polygon coloured by the field through the colormap and shaded
by how squarely it faces the viewer; its edges are drawn thin, and the surface's open
edges (a cloth's outline and its tears) thick and black; a 1D mesh is drawn as coloured
lines.  The colour bar gives the field's range (the same for every frame of a GIF), the
title the scene and the frame's time.

Nothing here is imported before a picture is asked for: matplotlib is imported inside the
functions (start-up time of the command line).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gmrules.engine.errors import StudyError
from gmrules.engine.mesh.files import MARK, atomic_write
from gmrules.engine.mesh.series import Frame, read_frame
from gmrules.engine.mesh.surface import Surface, field_names, field_on, surface_of

__all__ = ["PREVIEW_FRAMES", "PREVIEW_WIDTH", "VIEWS", "Picture", "auto_view", "need_matplotlib",
           "preview_gif", "render_gif", "render_png"]

VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # view -> (towards the viewer, up); gravity is -y in the shipped scenes, so y is up
    "iso": ((1.0, 0.8, 1.6), (0.0, 1.0, 0.0)),
    "x": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "y": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
    "z": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
}
"""The views: ``x``, ``y``, ``z`` look along that axis from its + side (``z``: x to the
right, y up; ``x``: -z to the right, y up; ``y``: from above, x to the right), ``iso`` from
(1, 0.8, 1.6) with y up."""

_AXIS_NAMES = {"x": ("-z", "y"), "y": ("x", "-z"), "z": ("x", "y")}
_PLAIN = (0.62, 0.74, 0.86)  # the colour of a surface without a field
_GIF_FRAME_MS = 80


@dataclass
class Picture:
    """How to draw.

    Attributes:
        field: the field to colour by; ``""``: the default (``vel`` if the frame has it,
            else its first field, else none); None: no field (one plain colour).
        view: a key of :data:`VIEWS`, or ``auto``: face-on to a flat first frame (along z
            for a cloth in the xy plane, see :func:`auto_view`), else ``iso``.
        width: width of the picture, pixels (the height is 3/4 of it).
        edges: draw every polygon's edges (open edges are always drawn).
        cmap: a matplotlib colormap name.
    """

    field: str | None = ""
    view: str = "auto"
    width: int = 800
    edges: bool = True
    cmap: str = "viridis"


def need_matplotlib() -> None:
    """Raise a :class:`StudyError` saying how to install matplotlib when it is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise StudyError("drawing pictures needs matplotlib: pip install 'gmrules[plot]'") \
            from None


def render_png(frame: Frame, path: str | os.PathLike, picture: Picture, name: str = "",
               overwrite: bool = False) -> str:
    """Draw ``frame`` to the PNG ``path``; returns the path.

    Raises:
        StudyError: matplotlib is missing.
        MeshError: the frame cannot be read or drawn, or has no such field.
        OutputError: ``path`` may not be written.
    """
    scene = _Scene([frame], picture)
    fig, draw = _figure(scene, picture, name)
    draw(0)
    out = os.fspath(path)
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png",
                                              metadata={"Software": f"matplotlib; {MARK}"}),
                 "picture", overwrite)
    _close(fig)
    return out


def render_gif(frames: Sequence[Frame], path: str | os.PathLike, picture: Picture,
               name: str = "", overwrite: bool = False, frame_ms: int = _GIF_FRAME_MS) -> str:
    """Draw ``frames`` as the animated GIF ``path`` (``frame_ms`` ms each, looping); one
    colour range and one field of view for them all.  Returns the path.

    Raises:
        as :func:`render_png`.
    """
    from PIL import Image

    scene = _Scene(frames, picture)
    fig, draw = _figure(scene, picture, name)
    images = []
    for redraw in _frames_on(fig, draw, len(frames)):
        redraw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        images.append(Image.fromarray(rgb).quantize(colors=255, dither=Image.Dither.NONE))
    _close(fig)
    out = os.fspath(path)

    def write(tmp: str) -> None:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=frame_ms, loop=0, comment=MARK.encode())

    atomic_write(out, write, "picture", overwrite)
    return out


def _frames_on(fig: Any, draw: Any, n: int) -> list[Any]:
    """One callable per frame that leaves frame i drawn on the canvas.  The layout is
    computed once and what does not change (axes, ticks, colour bar) drawn once; each frame
    then draws only its mesh and its title over that background (blitting: the mesh stays
    inside the axes, 5 % from their edges, so nothing it covers is redrawn)."""
    ax = fig.axes[0]
    draw(n - 1)
    fig.canvas.draw()  # the layout, with a title and a mesh in place
    fig.set_layout_engine("none")  # keeps the positions it computed
    for artist in [*ax.collections]:
        artist.remove()
    ax.title.set_visible(False)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    ax.title.set_visible(True)

    def frame(i: int) -> Any:
        def redraw() -> None:
            fig.canvas.restore_region(background)
            draw(i)
            for artist in [*ax.collections, ax.title]:
                ax.draw_artist(artist)

        return redraw

    return [frame(i) for i in range(n)]


class _Scene:
    """The frames read and projected, the field's values and the common ranges."""

    def __init__(self, frames: Sequence[Frame], picture: Picture) -> None:
        need_matplotlib()
        if picture.view not in (*VIEWS, "auto"):
            raise StudyError(f"unknown view {picture.view!r}",
                             hint=f"one of auto, {', '.join(VIEWS)}")
        self.frames = list(frames)
        self.meshes = [read_frame(f) for f in self.frames]
        self.surfaces = [surface_of(m) for m in self.meshes]
        for f, s in zip(self.frames, self.surfaces, strict=True):
            if s.empty:
                raise StudyError(f"{f.path}: the frame has no cell to draw")
        self.view = auto_view(self.surfaces[0].points) if picture.view == "auto" \
            else picture.view
        self.rot = _rotation(*VIEWS[self.view])
        self.field = self._field(picture.field)
        self.values = [field_on(m, s, self.field) if self.field else None
                       for m, s in zip(self.meshes, self.surfaces, strict=True)]
        self.proj = [s.points @ self.rot.T for s in self.surfaces]  # (P, 3): right, up, depth
        lo = np.min([p[:, :2].min(axis=0) for p in self.proj], axis=0)
        hi = np.max([p[:, :2].max(axis=0) for p in self.proj], axis=0)
        pad = 0.05 * max(float((hi - lo).max()), 1e-9)
        self.lo, self.hi = lo - pad, hi + pad
        self.vmin, self.vmax = self._range()

    def _field(self, wanted: str | None) -> str | None:
        if wanted is None:
            return None
        names = field_names(self.meshes[-1])
        if wanted:
            return wanted  # field_on names the fields when a frame lacks it
        return "vel" if "vel" in names else (names[0] if names else None)

    def _range(self) -> tuple[float, float]:
        if self.values is None or self.field is None:
            return 0.0, 1.0
        vals = [np.concatenate(v) for v in self.values if v is not None]
        allv = np.concatenate(vals) if vals else np.zeros(1)
        allv = allv[np.isfinite(allv)]
        if not allv.size:
            return 0.0, 1.0
        lo, hi = float(allv.min()), float(allv.max())
        return (lo, hi) if hi > lo else (lo - 0.5, lo + 0.5)


def auto_view(points: np.ndarray) -> str:
    """``z``, ``x`` or ``y`` for points (P, 3) that are flat along that axis (its extent
    below 1e-6 of the largest), else ``iso``."""
    extent = np.ptp(points, axis=0) if len(points) else np.zeros(3)
    flat = np.flatnonzero(extent <= 1e-6 * max(float(extent.max(initial=0.0)), 1e-300))
    for axis in (2, 0, 1):
        if axis in flat:
            return "xyz"[axis]
    return "iso"


def _rotation(toward: tuple[float, float, float], up: tuple[float, float, float]) -> np.ndarray:
    """Rows: right, up, toward the viewer (3, 3), orthonormal."""
    f = np.asarray(toward, dtype=np.float64)
    f /= np.linalg.norm(f)
    u = np.asarray(up, dtype=np.float64)
    u = u - f * (u @ f)
    u /= np.linalg.norm(u)
    return np.stack([np.cross(u, f), u, f])


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _figure(scene: _Scene, picture: Picture, name: str) -> tuple[Any, Any]:
    """The figure, and ``draw(i)``, which puts frame ``i`` on it."""
    plt = _pyplot()
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    dpi = 100
    fig, ax = plt.subplots(figsize=(picture.width / dpi, 0.75 * picture.width / dpi), dpi=dpi,
                           layout="constrained")
    cmap = plt.get_cmap(picture.cmap)
    norm = Normalize(scene.vmin, scene.vmax)
    if scene.field:
        bar = fig.colorbar(ScalarMappable(norm, cmap), ax=ax, shrink=0.85, pad=0.02)
        vector = scene.meshes[-1].point_data.get(scene.field, np.zeros((1, 1)))
        bar.set_label(f"|{scene.field}|" if np.ndim(vector) > 1 and
                      np.shape(vector)[1] > 1 else scene.field)
    _axes(ax, scene, scene.view)

    def draw(i: int) -> None:
        for artist in [*ax.collections]:
            artist.remove()
        _draw_frame(ax, scene, i, picture, cmap, norm)
        t = scene.frames[i].t
        title = name or os.path.splitext(os.path.basename(scene.frames[i].path))[0]
        ax.set_title(f"{title}   t = {t:.4g} s" if t is not None else title)

    return fig, draw


def _axes(ax: Any, scene: _Scene, view: str) -> None:
    ax.set_xlim(scene.lo[0], scene.hi[0])
    ax.set_ylim(scene.lo[1], scene.hi[1])
    ax.set_aspect("equal")
    if view in _AXIS_NAMES:
        right, up = _AXIS_NAMES[view]
        ax.set_xlabel(f"{right} (m)")
        ax.set_ylabel(f"{up} (m)")
    else:
        ax.set_axis_off()


def _draw_frame(ax: Any, scene: _Scene, i: int, picture: Picture, cmap: Any,
                norm: Any) -> None:
    from matplotlib.collections import LineCollection, PolyCollection

    s: Surface = scene.surfaces[i]
    p = scene.proj[i]
    values = scene.values[i]
    if len(s.faces):
        order = np.argsort(p[s.faces, 2].mean(axis=1), kind="stable")  # far ones first
        faces = s.faces[order]
        colours = _face_colours(p, faces, None if values is None else values[0][order],
                                cmap, norm)
        many = len(faces) > 20000
        scale = picture.width / 800
        ax.add_collection(PolyCollection(
            p[faces, :2], facecolors=colours,
            edgecolors=(0.1, 0.1, 0.1, 0.35) if picture.edges and not many else "face",
            linewidths=0.3 * scale))
        if len(s.edges):
            ax.add_collection(LineCollection(p[s.edges, :2], colors="black",
                                             linewidths=max(0.6, 1.4 * scale)))
    if len(s.lines):
        lines = LineCollection(p[s.lines, :2], linewidths=3.0, capstyle="round")
        if values is None:
            lines.set_color(_PLAIN)
        else:
            lines.set_color(cmap(norm(values[1])))
        ax.add_collection(lines)
        ax.scatter(p[:, 0], p[:, 1], s=6, color="black", zorder=3)


def _face_colours(p: np.ndarray, faces: np.ndarray, values: np.ndarray | None, cmap: Any,
                  norm: Any) -> np.ndarray:
    """RGBA (F, 4) of each polygon: its colour, darkened the more it turns away from the
    viewer (two-sided: a face seen from behind is lit as from the front)."""
    if values is None:
        rgba = np.tile([*_PLAIN, 1.0], (len(faces), 1))
    else:
        rgba = np.asarray(cmap(norm(values)), dtype=np.float64)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    facing = np.abs(n[:, 2]) / np.where(length > 0, length, 1.0)
    rgba[:, :3] *= (0.55 + 0.45 * facing)[:, None]
    return rgba


def _close(fig: Any) -> None:
    _pyplot().close(fig)


PREVIEW_FRAMES = 20
"""``gmrules run --preview`` draws at most this many frames, evenly spaced, the last one
included."""

PREVIEW_WIDTH = 360
"""The width of ``preview.gif``, pixels."""


def preview_gif(series: str | os.PathLike, overwrite: bool = False,
                view: str = "auto") -> tuple[str, int]:
    """Write ``preview.gif`` beside the ``.pvd`` ``series``: a few of its frames, small.

    Returns:
        ``(path, frames drawn)``.

    Raises:
        as :func:`render_png`.
    """
    from gmrules.engine.mesh.series import series_frames

    frames = series_frames(series)
    picks = np.unique(np.linspace(0, len(frames) - 1, min(len(frames), PREVIEW_FRAMES))
                      .round().astype(np.int64))
    chosen = [frames[int(i)] for i in picks]
    out = os.path.join(os.path.dirname(os.path.abspath(series)), "preview.gif")
    name = os.path.splitext(os.path.basename(series))[0]
    render_gif(chosen, out, Picture(view=view, width=PREVIEW_WIDTH), name, overwrite,
               frame_ms=max(_GIF_FRAME_MS, 2000 // len(chosen)))
    return out, len(chosen)
