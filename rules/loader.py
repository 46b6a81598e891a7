"""Load a `.rules` file together with every file it ``use``\\ s.

``use "std/mass_spring"`` loads ``mass_spring.rules`` from the standard library shipped in
``gmrules/rules/std/``; any other path is relative to the folder of the file that uses it.
``.rules`` is appended when the path has no suffix.  Each file is loaded once, however many
files use it; a cycle of uses is an error at the ``use`` that closes it.
"""

from __future__ import annotations

import errno
import importlib.resources
import os
import stat
from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path

from gmrules.rules import ast
from gmrules.rules.errors import Diagnostic, SourceError
from gmrules.rules.parser import parse

__all__ = ["MAX_BYTES", "STD_PREFIX", "LoadError", "Program", "load", "load_text", "read_source",
           "std_folder"]

STD_PREFIX = "std/"
"""A ``use`` path starting with this names a file of the standard library."""

MAX_BYTES = 64 * 2**20
"""The largest `.rules` file read (64 MiB): a bigger one is an error, not an endless read."""


class LoadError(SourceError):
    """A ``use`` cannot be followed: a missing file or a cycle of uses."""


@dataclass
class Program:
    """A main file and every file it uses, directly or not.

    Attributes:
        files: every file once, in dependency order (a used file before its users); the
            main file is last.
        main: the file that was loaded.
        loaded_by: a used file's path -> the ``use`` that first loaded it and the path of the
            file that holds that ``use``.
    """

    files: list[ast.File]
    main: ast.File
    loaded_by: dict[str, tuple[ast.Use, str]] = field(default_factory=dict)


def std_folder() -> Traversable:
    """The folder of the shipped standard library."""
    return importlib.resources.files("gmrules.rules") / "std"


def _with_suffix(name: str) -> str:
    return name if name.endswith(".rules") else name + ".rules"


def _error(code: str, message: str, file: ast.File, span: ast.Span | None, hint: str | None = None
           ) -> LoadError:
    line, col = (span.line, span.col) if span is not None else (1, 1)
    lines = file.source.split("\n")
    source_line = lines[line - 1].rstrip("\r") if span is not None and line <= len(lines) else None
    end_col = span.end_col if span is not None and span.end_line == line else None
    return LoadError(
        Diagnostic(
            file=file.path, line=line, col=col, severity="error", code=code, message=message,
            hint=hint, source_line=source_line, end_col=end_col,
        )
    )


def read_source(where: Traversable | Path, limit: int = MAX_BYTES) -> bytes:
    """The bytes of a `.rules` file: a regular file (symlinks followed) of at most ``limit``
    bytes.  A FIFO, a device (``/dev/zero``), a folder or a bigger file is never read.

    Raises:
        OSError: the file cannot be read; ``strerror`` says why.
        ValueError: the path holds a NUL character.
    """
    if isinstance(where, Path):
        fd = os.open(where, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise OSError(errno.EINVAL, "it is not a regular file (a folder, FIFO or "
                                            "device)")
            data = f.read(limit + 1)
    else:  # the shipped library as package data (a zip, say)
        data = where.read_bytes()
    if len(data) > limit:
        raise OSError(errno.EFBIG, f"it is larger than {limit // 2**20} MiB")
    return data


class _Loader:
    """One load: the files seen so far and the chain of uses being followed."""

    def __init__(self, std: Traversable | Path) -> None:
        self.std = std
        self.done: dict[str, ast.File] = {}
        self.order: list[ast.File] = []
        self.active: list[str] = []
        self.loaded_by: dict[str, tuple[ast.Use, str]] = {}

    def resolve(self, use: ast.Use, user: ast.File) -> Traversable | Path:
        if use.path.startswith(STD_PREFIX):
            return self.std.joinpath(*_with_suffix(use.path[len(STD_PREFIX):]).split("/"))
        return Path(user.path).parent / _with_suffix(use.path)

    @staticmethod
    def key(where: Traversable | Path) -> str:
        if isinstance(where, Path):
            try:
                return str(where.resolve())
            except OSError:
                return str(where.absolute())
        return str(where)

    def visit(self, file: ast.File, key: str) -> None:
        """Load every file ``file`` uses, then record ``file`` itself."""
        self.active.append(key)
        for decl in file.decls:
            if isinstance(decl, ast.Use):
                self.follow(decl, file)
        self.active.pop()
        self.done[key] = file
        self.order.append(file)

    def follow(self, use: ast.Use, user: ast.File) -> None:
        if "\0" in use.path:
            raise _error("E-use-nul", "the path of 'use' holds a NUL character (\\0)", user,
                         use.span, "write the path of a .rules file without control characters")
        where = self.resolve(use, user)
        key = self.key(where)
        if key in self.done:
            return
        if key in self.active:
            cycle = [*self.active[self.active.index(key):], key]
            names = " -> ".join(Path(k).name for k in cycle)
            raise _error("E-use-cycle", f"cycle of uses: {names}", user, use.span,
                         "a file cannot use itself, directly or through other files")
        try:
            data = read_source(where)
        except FileNotFoundError:
            std = use.path.startswith(STD_PREFIX)
            hint = ("the standard library has no file of that name" if std
                    else f"looked for {where}")
            raise _error("E-use-missing", f"cannot find the file '{use.path}'", user, use.span,
                         hint) from None
        except OSError as exc:
            raise _error("E-use-unreadable", f"cannot read the file '{use.path}': "
                         f"{exc.strerror or exc}", user, use.span,
                         f"looked at {where}; 'use' reads regular files of at most "
                         f"{MAX_BYTES // 2**20} MiB") from None
        shown = str(where) if isinstance(where, Path) else use.path
        self.loaded_by.setdefault(shown, (use, user.path))
        self.visit(parse(data, shown), key)


def load_text(text: str, path: str = "<string>", *, std: Traversable | Path | None = None
              ) -> Program:
    """Parse ``text`` as the file ``path`` and load what it uses.

    Args:
        text: the main file's source.
        path: its name (relative uses are resolved from its folder).
        std: the standard library folder (default: the shipped one).

    Raises:
        RulesSyntaxError: in any of the files.
        LoadError: for a missing file or a cycle of uses.
    """
    loader = _Loader(std if std is not None else std_folder())
    main = parse(text, path)
    key = _Loader.key(Path(path)) if path != "<string>" else path
    loader.visit(main, key)
    return Program(files=loader.order, main=main, loaded_by=loader.loaded_by)


def load(path: str | Path, *, std: Traversable | Path | None = None) -> Program:
    """Load a `.rules` file and every file it uses.

    Raises:
        RulesSyntaxError: in any of the files.
        LoadError: for a missing file (this one included) or a cycle of uses.
    """
    try:
        data = read_source(Path(path))
    except (OSError, ValueError) as exc:
        why = (exc.strerror or str(exc)) if isinstance(exc, OSError) else \
            "the path holds a NUL character (\\0)"
        raise LoadError(
            Diagnostic(file=str(path).replace("\0", "\\0"), line=1, col=1, severity="error",
                       code="E-file-missing", message=f"cannot read the file: {why}")
        ) from None
    loader = _Loader(std if std is not None else std_folder())
    main = parse(data, str(path))
    loader.visit(main, _Loader.key(Path(path)))
    return Program(files=loader.order, main=main, loaded_by=loader.loaded_by)
