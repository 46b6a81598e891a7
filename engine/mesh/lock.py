"""An advisory lock on an output series: a lock file holding its owner's pid.

The lock of ``out/rope.pvd`` is ``out/.rope.pvd.lock``, created with ``O_EXCL`` and holding
``PID HOST START`` (``START``: the process's start time in clock ticks from
``/proc/PID/stat``, so that a recycled pid is not taken for the owner).  A lock whose owner
is gone (same host, no such process, or another process under that pid) is stale and is
taken over.  Advisory: only gmrules runs look at it.
"""

from __future__ import annotations

import contextlib
import os
import socket

from gmrules.engine.errors import OutputError

__all__ = ["SeriesLock"]


def _start_time(pid: int) -> str:
    """The start time of process ``pid`` (clock ticks since boot), or ``"-"`` unknown."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            text = f.read()
    except OSError:
        return "-"
    fields = text[text.rfind(")") + 2:].split()
    return fields[19] if len(fields) > 19 else "-"


def _alive(pid: int, start: str) -> bool:
    """Whether process ``pid`` (started at ``start``, ``"-"`` unknown) still runs here."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, owned by someone else
    now = _start_time(pid)
    return start == "-" or now == "-" or now == start


class SeriesLock:
    """The lock on the series written to ``path``.

    Args:
        path: the series (its index) or single output file.

    Attributes:
        file: the lock file.
        taken_over: ``"pid N"`` of a stale (or, with ``force``, foreign) lock replaced by
            :meth:`acquire`, else None.
    """

    def __init__(self, path: str) -> None:
        folder, base = os.path.split(os.path.abspath(path))
        self.file = os.path.join(folder, f".{base}.lock")
        self.folder = folder
        self.held = False
        self.taken_over: str | None = None
        self._mine = f"{os.getpid()} {socket.gethostname()} {_start_time(os.getpid())}\n"

    def acquire(self, force: bool = False) -> None:
        """Take the lock; a stale lock is replaced, a live one only with ``force``.

        Raises:
            OutputError: another run holds it (naming the folder, the pid, what to do).
            OSError: the folder cannot be written.
        """
        for _ in range(3):
            try:
                fd = os.open(self.file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                owner = self._owner()
                if owner is not None and not force:
                    raise OutputError(
                        f"the output series in {self.folder} is being written by another "
                        f"gmrules run ({owner}, lock file {self.file}); use --out DIR to "
                        "write elsewhere, or --overwrite if that run is gone", self.folder
                    ) from None
                self.taken_over = owner or self._describe()
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.file)
                continue
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(self._mine)
            self.held = True
            return
        raise OutputError(f"cannot take the lock {self.file}: other runs keep taking it; use "
                          "--out DIR to write elsewhere", self.folder)

    def _read(self) -> list[str]:
        try:
            with open(self.file, encoding="utf-8", errors="replace") as f:
                return f.read(256).split()
        except OSError:
            return []

    def _describe(self) -> str:
        fields = self._read()
        return f"pid {fields[0]}" if fields else "an unreadable lock"

    def _owner(self) -> str | None:
        """``"pid N on HOST"`` of a live owner, None when the lock is stale."""
        fields = self._read()
        if len(fields) < 2 or not fields[0].isdigit():
            return None  # empty or garbled: its writer died before writing it
        pid, host = int(fields[0]), fields[1]
        start = fields[2] if len(fields) > 2 else "-"
        if host != socket.gethostname():
            return f"pid {pid} on {host}"  # cannot tell: assume it runs
        return f"pid {pid}" if _alive(pid, start) else None

    def release(self) -> None:
        """Remove the lock file if this process still holds it."""
        if not self.held:
            return
        self.held = False
        try:
            with open(self.file, encoding="utf-8") as f:
                if f.read() != self._mine:
                    return
            os.unlink(self.file)
        except OSError:
            pass
