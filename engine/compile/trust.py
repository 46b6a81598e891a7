"""Folders and files that code may be loaded from: the user's own, writable by nobody else.

numba unpickles its cache files (``*.nbi``, ``*.nbc``), and unpickling runs code, so a
folder that holds them is trusted only when another user can neither write into it nor
replace it:

* the folder itself (and the folders gmrules makes private, :func:`make_private`) is owned
  by the current user and not writable by group or others;
* every folder above it is owned by the user or by root, and is not writable by everyone
  unless it has the sticky bit (``/tmp``: others cannot rename what is ours).  A
  group-writable folder above is accepted: its group is the owner's choice;
* a file loaded from it is a regular file (not a link), owned by the user and not writable
  by group or others.

These checks are ``stat`` calls only: a few microseconds per folder.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

__all__ = ["GROUP_OTHER_WRITE", "ancestor_problem", "ancestors", "file_problem",
           "folder_problem", "make_private"]

GROUP_OTHER_WRITE = stat.S_IWGRP | stat.S_IWOTH
"""The mode bits that let someone else write."""


def make_private(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents with mode 0700; returns those created.

    Raises:
        FileExistsError, NotADirectoryError: a file is in the way.
        OSError: a folder cannot be created.
    """
    missing: list[Path] = []
    path = folder
    while not os.path.lexists(path) and path != path.parent:
        missing.append(path)
        path = path.parent
    for path in reversed(missing):
        try:
            path.mkdir(mode=0o700)
        except FileExistsError:  # another run made it meanwhile: checked like any
            if not path.is_dir():
                raise
    return missing[::-1]


def _writers(mode: int) -> str:
    who = [w for bit, w in ((stat.S_IWGRP, "its group"), (stat.S_IWOTH, "others"))
           if mode & bit]
    return " and ".join(who)


def folder_problem(path: Path, uid: int) -> str | None:
    """Why ``path`` is no folder to load code from (None: it is one): not a folder, owned
    by someone else, or writable by group or others."""
    st = os.stat(path)
    if not stat.S_ISDIR(st.st_mode):
        return "not a folder"
    return _owner_problem(st, uid)


def _owner_problem(st: os.stat_result, uid: int) -> str | None:
    """Owned by someone else than ``uid``, or writable by group or others (None: neither)."""
    if st.st_uid != uid:
        return f"owned by uid {st.st_uid}, not by you (uid {uid})"
    if st.st_mode & GROUP_OTHER_WRITE:
        return (f"writable by {_writers(st.st_mode)} "
                f"(mode {stat.S_IMODE(st.st_mode):04o})")
    return None


def ancestor_problem(path: Path, uid: int) -> str | None:
    """Why the folder ``path`` above a trusted folder lets someone else replace it (None:
    it does not): owned by neither the user nor root, or writable by everyone without the
    sticky bit."""
    st = os.stat(path)
    if st.st_uid not in (uid, 0):
        return f"owned by uid {st.st_uid} (neither you nor root), who can replace what is in it"
    if st.st_mode & stat.S_IWOTH and not st.st_mode & stat.S_ISVTX:
        return (f"writable by everyone without the sticky bit "
                f"(mode {stat.S_IMODE(st.st_mode):04o})")
    return None


def ancestors(folder: Path, skip: Iterable[Path] = ()) -> list[Path]:
    """The folders above ``folder``, both as written and with links resolved, less
    ``skip``."""
    out: dict[Path, None] = {}
    skipped = set(skip)
    for start in (Path(os.path.abspath(folder)), Path(os.path.realpath(folder))):
        for parent in start.parents:
            if parent not in skipped:
                out[parent] = None
    return list(out)


def file_problem(path: Path, uid: int) -> str | None:
    """Why the file ``path`` must not be loaded (None: it may be): not a regular file,
    owned by someone else, or writable by group or others (a link is never followed)."""
    st = os.lstat(path)
    if not stat.S_ISREG(st.st_mode):
        return "not a regular file"
    return _owner_problem(st, uid)
