"""The progress bar of ``gmrules run``: on a terminal it shows steps, simulated time,
steps/s, ETA and rewrites; it is absent with ``--quiet``, with ``--json`` and when stderr is
not a terminal.  The command runs in a child process whose stderr is a pseudo-terminal."""

from __future__ import annotations

import io
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
from gmrules.engine.cli.progress import ProgressBar, TqdmBar, progress_bar

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
STEPS = 20
DT = 0.0005  # the tearing cloth's
TIMEOUT_S = 120.0


def _command(out: Path, *extra: str) -> list[str]:
    """The tearing cloth, small and tearing at once (8 × 8, tears at 0.2 % strain)."""
    return [sys.executable, "-m", "gmrules.engine", "run", str(EXAMPLES / "tearing_cloth.rules"),
            "-p", "n=8", "-p", "tear_strain=0.002", "--steps", str(STEPS), "--backend", "numpy",
            "--out", str(out), "--overwrite", *extra]


def _stderr_of(argv: list[str], tty: bool, env: dict[str, str] | None = None) -> str:
    """Run ``argv`` with stderr on a pseudo-terminal (``tty``) or a pipe; its stderr."""
    master, slave = os.openpty()
    try:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=slave if tty else subprocess.PIPE, env=env)
    finally:
        os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None and not tty:
                break
        piped = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))[1]
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, (b"".join(chunks) + (piped or b"")).decode(errors="replace")
    return (b"".join(chunks) + (piped or b"")).decode(errors="replace")


def _assert_bar(text: str) -> None:
    assert f"{STEPS}/{STEPS} steps" in text
    assert "steps/s" in text and "ETA" in text
    assert f"t = {STEPS * DT:.4g} s" in text
    rewrites = [int(n) for n in re.findall(r"(\d+) rewrites", text)]
    assert rewrites and rewrites[-1] > 0 and rewrites == sorted(rewrites)


def test_the_bar_appears_on_a_terminal(tmp_path: Path) -> None:
    pytest.importorskip("tqdm")
    text = _stderr_of(_command(tmp_path), tty=True)
    _assert_bar(text)
    assert "\r" in text and "%|" in text  # tqdm's bar, redrawn in place


def test_without_tqdm_the_built_in_bar_says_the_same(tmp_path: Path) -> None:
    stub = tmp_path / "stub"
    stub.mkdir()
    (stub / "tqdm.py").write_text("raise ImportError('tqdm is not installed')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(stub),
                                                       os.environ.get("PYTHONPATH", "")]))
    text = _stderr_of(_command(tmp_path), tty=True, env=env)
    _assert_bar(text)
    assert "\r[" in text and "%|" not in text


@pytest.mark.parametrize("extra", [("--quiet",), ("--json",)], ids=["quiet", "json"])
def test_no_bar_with_quiet_or_json(tmp_path: Path, extra: tuple[str, ...]) -> None:
    text = _stderr_of(_command(tmp_path, *extra), tty=True)
    assert "steps/s" not in text and "rewrites" not in text and "\r" not in text


def test_no_bar_when_stderr_is_not_a_terminal(tmp_path: Path) -> None:
    text = _stderr_of(_command(tmp_path), tty=False)
    assert "steps/s" not in text and "\r" not in text


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_choice() -> None:
    pytest.importorskip("tqdm")
    info = lambda: (0.5, 3)  # noqa: E731
    assert progress_bar(io.StringIO(), info) is None  # not a terminal
    assert progress_bar(_Terminal(), info, quiet=True) is None
    assert progress_bar(_Terminal(), info, json=True) is None
    assert isinstance(progress_bar(_Terminal(), info), TqdmBar)


def test_built_in_bar_line_and_warnings() -> None:
    stream = io.StringIO()
    bar = ProgressBar(stream, width=10, info=lambda: (0.25, 7))
    bar(5, 10)
    bar.write("gmrules: warning: something")
    bar(10, 10)
    text = stream.getvalue()
    assert "\r[#####     ] 5/10 steps  t = 0.25 s" in text and "7 rewrites" in text
    assert "\r\033[Kgmrules: warning: something\n" in text  # the bar's line cleared first
    assert "\r[##########] 10/10 steps" in text and text.endswith("\n")


def test_without_tqdm_the_choice_is_the_built_in_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm: ImportError
    assert isinstance(progress_bar(_Terminal(), lambda: (0.0, 0)), ProgressBar)
