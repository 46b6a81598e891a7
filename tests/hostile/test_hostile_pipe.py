"""A reader that goes away (``gmrules explain S | head -1``): gmrules stops quietly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_CHILD = """
import os, sys
r, w = os.pipe()
os.close(r)                                   # the reader is gone before anything is written
sys.stdout = open(w, "w", buffering=1)        # line-buffered: print writes at once
from gmrules.engine.cli.main import main
code = main(["explain", {scene!r}])
sys.stderr.write(f"rc={{code}}\\n")
"""


def test_a_closed_pipe_is_no_error() -> None:
    """It printed ``gmrules: error: [Errno 32] Broken pipe`` before; now it exits 141
    (as a process killed by SIGPIPE reports in a shell) and says nothing."""
    scene = str(ROOT / "examples" / "tearing_cloth.rules")
    out = subprocess.run([sys.executable, "-c", _CHILD.format(scene=scene)],
                         capture_output=True, text=True, timeout=300)
    assert out.stderr.strip() == "rc=141", out.stderr
