"""Writing files safely: checked targets, atomic replacement, the umask, stale temporaries.

Every file gmrules writes (frames, series indexes, checkpoints, ``apply -o``) goes through
:func:`atomic_write`: the data goes to a hidden temporary file ``.STEM.XXXXXXXX.tmpEXT`` in
the target's folder (created with mode 0666 minus the umask, like any file a program opens),
which then replaces the target with ``os.replace``.  Before that, :func:`check_target`
makes sure the target is either missing or a regular file that gmrules wrote (or
``overwrite`` is set): a device, a FIFO, a socket or a folder is never replaced.
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import stat
import zipfile
from collections.abc import Callable

from gmrules.engine.errors import OutputError

__all__ = ["JBA_HEAD", "MARK", "atomic_write", "check_target", "describe_os_error", "no_nul",
           "stale_temporaries",
           "written_by_gmrules"]

MARK = "written by gmrules"
"""The comment gmrules puts into the text files it writes itself (``.pvd``, ``.xdmf``)."""

JBA_HEAD = b"Jerboa JBA Generic Format\nversion 1\nname gmrules\n"
"""How a JBA file gmrules wrote starts (:mod:`~gmrules.engine.mesh.jba`)."""

_SNIFF = 4096
"""Bytes read from an existing file to recognise it."""


def no_nul(path: str | os.PathLike, what: str) -> str:
    """``path`` as a string; a NUL byte in it is an :class:`OutputError` naming ``what``."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\x00" in text:
        raise OutputError(f"{what} {text!r} contains a NUL byte, which no file name can "
                          "hold; remove it from the path", text)
    return text


def written_by_gmrules(path: str) -> bool:
    """Whether the regular file ``path`` looks like one gmrules wrote: a checkpoint (a zip
    holding ``meta.npy`` and ``alphas.npy``), a text file with :data:`MARK`, a JBA file
    that starts with :data:`JBA_HEAD`, or a mesh file meshio wrote (its name in the first
    4 KiB, as vtu, vtk, obj, off, ply, msh... put it)."""
    try:
        with open(path, "rb") as f:
            head = f.read(_SNIFF)
        if head.startswith(b"PK"):
            with zipfile.ZipFile(path) as z:
                return {"meta.npy", "alphas.npy"} <= set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return MARK.encode() in head or b"meshio" in head or head.startswith(JBA_HEAD)


def check_target(path: str, what: str, overwrite: bool = False,
                 owned: Callable[[str], bool] = written_by_gmrules) -> None:
    """Check that ``path`` may be (re)placed by a file.

    Args:
        path: the target.
        what: what it is, for the message (``"checkpoint"``, ``"output"``).
        overwrite: replace a regular file gmrules did not write.
        owned: whether an existing regular file is one gmrules wrote.

    Raises:
        OutputError: a folder, a device, a FIFO or a socket at ``path`` (followed through
            symbolic links), a parent that is not a folder, or a foreign file.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return
    except NotADirectoryError:
        raise OutputError(f"{what} {path}: a parent of it is a file, not a folder; choose "
                          "another path", path) from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{what} {path} is a folder; give a file path, such as "
                          f"{os.path.join(path, 'NAME' + _example_ext(what))}", path)
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{what} {path} is not a regular file (a device, FIFO or socket); "
                          "gmrules writes only regular files: choose another path", path)
    if not overwrite and not owned(path):
        raise OutputError(f"{what} {path} exists and is not a file gmrules wrote; remove it, "
                          "choose another path, or pass --overwrite to replace it", path)


def _example_ext(what: str) -> str:
    return ".npz" if what == "checkpoint" else ".vtu"


def atomic_write(path: str, write: Callable[[str], None], what: str = "output",
                 overwrite: bool = False) -> None:
    """Call ``write(tmp)`` on a new hidden file next to ``path``, then move it onto ``path``.

    The temporary file is created with mode 0666 minus the umask; it is removed if
    ``write`` fails.  ``path`` is checked with :func:`check_target` first.

    Raises:
        OutputError: see :func:`check_target`.
        OSError: the folder cannot be written (its ``filename`` is the target).
    """
    check_target(path, what, overwrite)
    folder, base = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(base)
    while True:
        tmp = os.path.join(folder, f".{stem}.{secrets.token_hex(4)}.tmp{ext}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
        except OSError as e:
            raise OSError(e.errno, e.strerror, path) from e
    os.close(fd)
    try:
        write(tmp)
        check_target(path, what, overwrite=True)  # nothing else may have appeared there
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and not isinstance(e, OutputError) and \
                e.filename in (None, tmp):
            raise OSError(e.errno, e.strerror or str(e), path) from e
        raise


def stale_temporaries(path: str, frames: bool = True) -> list[str]:
    """The temporary files :func:`atomic_write` left for ``path`` (and, with ``frames``, for
    its numbered frames ``STEM_NNNNNN.*``), e.g. after ``kill -9``; call it only while
    holding the lock of ``path``, when no other run writes them.  Returns their paths."""
    folder, base = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(base)
    token = r"\.[0-9a-z_]{8}\.tmp"
    own = rf"\.{re.escape(stem)}{token}{re.escape(ext)}"
    numbered = rf"\.{re.escape(stem)}_\d{{6}}{token}(?:\.\w+)?"
    pattern = re.compile(f"{own}|{numbered}" if frames else own)
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return [os.path.join(folder, n) for n in sorted(names) if pattern.fullmatch(n)]


def describe_os_error(exc: OSError, hint: str) -> str:
    """``PATH: reason`` of a failed write, with what to do about a full disk or ``hint``."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        hint = "free some space, or write somewhere else"
    return f"{exc.filename}: {reason}; {hint}" if exc.filename else f"{reason}; {hint}"
