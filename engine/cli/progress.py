"""The progress bar of ``gmrules run`` on a terminal.

It shows the steps done, the simulated time, steps per second, the time left (ETA) and the
number of rewrites so far (matches that topological rules rewrote).  It is drawn by tqdm
when the ``progress`` extra is installed (``pip install 'gmrules[progress]'``: tqdm has no
dependencies of its own and writes plain ``\\r`` lines any terminal shows), else by the
built-in one-line :class:`ProgressBar`, which writes the same facts with ``\\r``.  Both are
redrawn at most every :data:`REDRAW_S` seconds, so a run of short steps does not pay for
them; tqdm is imported only when a bar is shown.

:func:`progress_bar` chooses: no bar with ``--quiet``, with ``--json`` or when stderr is
not a terminal.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, TextIO

__all__ = ["REDRAW_S", "ProgressBar", "TqdmBar", "progress_bar"]

REDRAW_S = 0.1
"""The bar is redrawn at most this often, s (and once at the end)."""

Info = Callable[[], tuple[float, int]]
"""``info() -> (simulated time in s, rewrites so far)``."""


def _no_info() -> tuple[float, int]:
    return float("nan"), 0


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    m, s = divmod(round(seconds), 60)
    return f"{m}:{s:02d}" if m else f"{s} s"


class ProgressBar:
    """The built-in bar: one line, rewritten with ``\\r``, ended by a newline at the end.

    Args:
        stream: where it is drawn (stderr).
        width: characters of the bar itself.
        info: the simulated time and the rewrites so far.
    """

    def __init__(self, stream: TextIO, width: int = 30, info: Info = _no_info) -> None:
        self.stream, self.width, self.info = stream, width, info
        self._last = 0.0
        self._start: tuple[int, float] | None = None
        self._shown = False

    def __call__(self, done: int, total: int) -> None:
        """After step ``done`` of ``total``."""
        now = time.perf_counter()
        if self._start is None:
            self._start = (done, now)
        if done < total and now - self._last < REDRAW_S:
            return
        self._last = now
        self.stream.write("\r" + self.line(done, total, now) + ("\n" if done >= total else ""))
        self.stream.flush()
        self._shown = done < total

    def line(self, done: int, total: int, now: float) -> str:
        """The text of the bar after step ``done``."""
        frac = min(done / total, 1.0) if total else 1.0
        bar = "#" * int(frac * self.width)
        d0, t0 = self._start or (done, now)
        rate = (done - d0) / (now - t0) if done > d0 and now > t0 else float("nan")
        eta = (total - done) / rate if rate > 0 else float("nan")
        t, rewrites = self.info()
        speed = f"{rate:.0f}" if rate == rate else "?"
        return (f"[{bar:<{self.width}}] {done}/{total} steps  t = {t:.4g} s  "
                f"{speed} steps/s  ETA {_clock(eta)}  {rewrites} rewrites")

    def write(self, message: str) -> None:
        """Print ``message`` on its own line (a warning) without breaking the bar."""
        if self._shown:
            self.stream.write("\r\033[K")
        self.stream.write(message + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line of an unfinished bar (the run stopped early)."""
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


class TqdmBar:
    """The bar drawn by tqdm (created at the first step, so that compiling and the start
    of the run do not count in its rate)."""

    def __init__(self, stream: TextIO, info: Info = _no_info) -> None:
        self.stream, self.info = stream, info
        self._bar: Any = None
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        """After step ``done`` of ``total``."""
        now = time.perf_counter()
        if self._bar is None:
            from tqdm import tqdm

            width = _columns(self.stream)
            self._bar = tqdm(total=total, initial=done - 1, file=self.stream, unit=" steps",
                             dynamic_ncols=width > 0, ncols=None if width > 0 else 100,
                             nrows=None if width > 0 else 24,  # else tqdm hides the bar
                             mininterval=0.0, miniters=1, leave=True,
                             bar_format="{percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                                        "steps  {desc}  {rate_fmt}  ETA {remaining}")
        if done < total and now - self._last < REDRAW_S:
            return
        self._last = now
        t, rewrites = self.info()
        self._bar.set_description_str(f"t = {t:.4g} s  {rewrites} rewrites", refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self.close()

    def write(self, message: str) -> None:
        """Print ``message`` on its own line without breaking the bar."""
        if self._bar is None:
            self.stream.write(message + "\n")
            return
        self._bar.write(message, file=self.stream)

    def close(self) -> None:
        """Finish the bar (its line stays)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def progress_bar(stream: TextIO, info: Info, quiet: bool = False,
                 json: bool = False) -> ProgressBar | TqdmBar | None:
    """The bar to show on ``stream``: None with ``quiet``, ``json`` or when ``stream`` is not
    a terminal; tqdm's when it is installed, else the built-in one."""
    if quiet or json or not _isatty(stream):
        return None
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return ProgressBar(stream, info=info)
    return TqdmBar(stream, info)


def _columns(stream: TextIO) -> int:
    """The terminal's width (0 when it does not say: a pseudo-terminal with no size)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        return 0


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or odd stream
        return False
