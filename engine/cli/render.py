"""``gmrules render``: a PNG or a GIF of a run's frames, without ParaView.

::

    gmrules render OUT.pvd|FRAME.vtu [-o out.png|out.gif] [--color FIELD|none]
                   [--view auto|iso|x|y|z] [--frames a:b:k] [--width PX] [--no-edges]
                   [--overwrite]

A ``.png`` shows one frame: the last one selected (``--frames``, default: all, so the last
frame of the series); a ``.gif`` shows every selected frame.  Without ``-o`` the picture is
``OUT.png`` beside the series.  ``--color`` names a point or cell field (a vector field
is drawn by its norm; default: ``vel`` when the frames have it), ``none`` draws one plain
colour.  The drawing is :mod:`gmrules.engine.study.render` (matplotlib, the ``plot``
extra: ``pip install 'gmrules[plot]'``); nothing of it is imported before this command runs.
"""

from __future__ import annotations

import argparse
import os

__all__ = ["HELP", "configure", "frames_argument", "run"]

HELP = "draw frames of a run as a PNG or a GIF (matplotlib)"


def frames_argument(text: str) -> slice:
    """``--frames a:b:k`` as a slice (argparse type)."""
    from gmrules.engine.mesh.series import frames_slice

    try:
        return frames_slice(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _width(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of pixels, got {text!r}") from None
    if not 64 <= value <= 8000:
        raise argparse.ArgumentTypeError(f"width must be 64 to 8000 pixels, got {value}")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules render``."""
    parser.add_argument("source", metavar="OUT.pvd|FRAME.vtu",
                        help="a series written by gmrules run, or one of its frames")
    parser.add_argument("-o", dest="output", metavar="out.png|out.gif",
                        help="the picture: .png (one frame) or .gif (the frames); default: "
                             "the series' name with .png, beside it")
    parser.add_argument("--color", metavar="FIELD|none", default="",
                        help="the point or cell field to colour by (default: vel when "
                             "present); none: one plain colour")
    parser.add_argument("--view", choices=("auto", "iso", "x", "y", "z"), default="auto",
                        help="look along x, y or z (from the + side), or iso; auto "
                             "(default): face-on to a flat first frame (along z for a "
                             "cloth in the xy plane), else iso")
    parser.add_argument("--frames", type=frames_argument, metavar="a:b:k",
                        help="the frames to draw (Python slice of the frame numbers; "
                             "a .png shows the last of them)")
    parser.add_argument("--width", type=_width, metavar="PX",
                        help="width in pixels (default: 800 for a .png, 480 for a .gif)")
    parser.add_argument("--no-edges", dest="edges", action="store_false",
                        help="do not draw every cell's edges (open edges are always drawn)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an output file gmrules did not write")


def run(args: argparse.Namespace) -> int:
    """Draw the picture and print where it went."""
    from gmrules.engine.errors import OutputError
    from gmrules.engine.mesh.series import select_frames, series_frames
    from gmrules.engine.study.render import Picture, need_matplotlib, render_gif, render_png

    need_matplotlib()
    frames = select_frames(series_frames(args.source), args.frames)
    out = args.output or os.path.splitext(args.source)[0] + ".png"
    kind = os.path.splitext(out)[1].lower()
    if kind not in (".png", ".gif"):
        raise OutputError(f"-o {out}: a picture is a .png or a .gif", out)
    picture = Picture(field=None if args.color == "none" else args.color, view=args.view,
                      width=args.width or (800 if kind == ".png" else 480), edges=args.edges)
    name = os.path.splitext(os.path.basename(args.source))[0]
    if kind == ".png":
        render_png(frames[-1], out, picture, name, args.overwrite)
    else:
        render_gif(frames, out, picture, name, args.overwrite)
    what = "1 frame" if kind == ".png" else f"{len(frames)} frames"
    print(f"{os.path.abspath(out)} ({what})")
    return 0
