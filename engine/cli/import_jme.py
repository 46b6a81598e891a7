"""``gmrules import-jme FILE.jme -o DIR``: a Jerboa editor file's rules as `.rules` files.

Each rule of the modeler becomes ``DIR/RULE.rules`` (``gmap N``, ``use "embeddings"``, the
rule: hooks, left and right graphs, node orbit labels, explicit arcs), and the modeler's
embeddings ``DIR/embeddings.rules`` (see :mod:`gmrules.rules.jme`)::

    $ gmrules import-jme modeler.jme -o imported
    imported/embeddings.rules
    imported/unsew_faces.rules
    gmrules: warning: modeler.jme: 1 Java expression not translated (...): extrude: n3.pos
    $ gmrules check imported/*.rules          # the topological verdicts

Java (embedding expressions, preconditions) becomes commented stubs, listed in a warning; a
rule with no hook is skipped with a warning.  An existing file in DIR is replaced only if
gmrules wrote it, or with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import os
import warnings

from gmrules.engine.errors import GmrulesWarning, OutputError

__all__ = ["HELP", "configure", "run"]

HELP = "translate a Jerboa editor file (.jme) into .rules files of topological rules"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules import-jme``."""
    parser.add_argument("jme", metavar="FILE.jme", help="the Jerboa editor file (XML)")
    parser.add_argument("-o", "--output", required=True, metavar="DIR",
                        help="the folder to write the .rules files into (created if missing)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace files in DIR even if gmrules did not write them")


def _write(path: str, text: str, overwrite: bool) -> None:
    from gmrules.engine.mesh.files import atomic_write

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    atomic_write(path, write, "output", overwrite)


def run(args: argparse.Namespace) -> int:
    """Translate, write the files, print their paths, warn about what was left out."""
    from gmrules.engine.mesh.files import check_target, no_nul
    from gmrules.rules.jme import EMBEDDINGS_FILE, read_jme

    folder = no_nul(args.output, "-o")
    result = read_jme(args.jme)
    files = [(EMBEDDINGS_FILE, result.embeddings)]
    files += [(f"{r.name}.rules", r.text) for r in result.rules]
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise OutputError(f"-o {folder}: not a folder; give the folder to write into", folder)
    for name, _ in files:  # every target before the first write
        check_target(os.path.join(folder, name), "output", args.overwrite)
    os.makedirs(folder, exist_ok=True)
    for name, text in files:
        path = os.path.join(folder, name)
        _write(path, text, args.overwrite)
        print(path)
    source = args.jme
    if result.java:
        listed = ", ".join(f"{j.rule}: {j.what}" for j in result.java)
        n = len(result.java)
        warnings.warn(GmrulesWarning(
            f"{source}: {n} piece{'s' if n != 1 else ''} of Java not translated (left as "
            f"commented stubs; embeddings get their default, preconditions are not "
            f"checked): {listed}"), stacklevel=2)
    for rule, why in result.skipped:
        warnings.warn(GmrulesWarning(f"{source}: rule {rule!r} not translated: {why}"),
                      stacklevel=2)
    for note in result.notes:
        warnings.warn(GmrulesWarning(f"{source}: {note}"), stacklevel=2)
    return 0
