"""Jerboa's JBA files: a G-map written dart by dart, read and written as a :class:`GMap`.

The format, as the Jerboa modeler writes it (text, one item a line)::

    Jerboa JBA Generic Format
    version 1
    name some.Modeler                       # the modeler that wrote it (not used here)
    dimension 2
    nbebd 1                                 # embeddings declared below
    ebdid 0 pos <a1, a2> some.Vec3          # id, name, orbit type, Java type
    6 0                                     # dart count, then one more integer (not used)
    0 1 5 0                                 # per dart: its id, then a0(d) .. an(d)
    ...
    pos 3                                   # per embedding: name, number of values
    0 5                                     #   the darts that share the value
    0.0 0.0 0.0                             #   the value
    ...

A JBA file is a G-map, not a cell list: the darts and alphas are taken as they are
(:func:`parse_jba` maps the dart ids, which need not be contiguous, to 0..n-1 in file
order) and checked with :func:`~gmrules.engine.gmap.validity.first_violation`.  The point
embedding (``pos``, or ``point``, on ``<a1..an>``, the vertex orbit) becomes ``pos : vec3
on vertex``; other embeddings whose Java type is known
(:data:`~gmrules.rules.java_types.JAVA_TYPES`: 3D vectors, double, float, int, boolean)
are kept on their orbit (on the cell orbit that holds it when their values agree over that
cell, e.g. ``<a1,a2>`` of a 3-G-map whose volumes are not sewn is the vertex); the others
(colours, labels...) are skipped with a :class:`~gmrules.engine.errors.MeshWarning` that
names them.  A corrupt file is a
:class:`~gmrules.engine.errors.MeshError` naming the file, the line and the dart.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
from gmrules.engine.errors import MeshError, MeshWarning
from gmrules.engine.gmap import CELL_ORBITS, GMap, MemoryBudget
from gmrules.engine.gmap.validity import first_violation
from gmrules.engine.mesh.files import JBA_HEAD, atomic_write
from gmrules.rules.java_types import POINT_NAMES, WRITE_TYPES, gmrules_type

__all__ = ["JBA_MAGIC", "is_jba", "jba_text", "parse_jba", "read_jba",
           "write_jba"]

JBA_MAGIC = "Jerboa JBA Generic Format"
"""The first line of every JBA file."""

_WIDTH = {"vec3": 3, "float": 1, "int": 1, "bool": 1, "mat3": 9}
_MAX_BYTES = 1 << 30


def is_jba(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a JBA file (by its suffix, ``.jba`` in any case)."""
    return os.fspath(path).lower().endswith(".jba")


class _Fail:
    """Raise :class:`MeshError` ``FILE:LINE: message`` for one file."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __call__(self, line: int | None, message: str) -> MeshError:
        where = f"{self.path}:{line}" if line is not None else self.path
        return MeshError(f"JBA file {where}: {message}", reason="format")


# ------------------------------------------------------------------------------ read


def read_jba(path: str | os.PathLike, budget: MemoryBudget | None = None) -> GMap:
    """Read a JBA file (see the module docstring).

    Raises:
        MeshError: ``"io"`` for a missing or unreadable file, ``"format"`` for a corrupt one
            (naming the line and the dart).
        MemoryBudgetError: the G-map would not fit.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"JBA file {path!r} does not exist or is not a regular file",
                        reason="io")
    try:
        with open(path, "rb") as f:
            data = f.read(_MAX_BYTES + 1)
    except OSError as e:
        raise MeshError(f"cannot read JBA file {path!r}: {e.strerror or e}", reason="io") from e
    if len(data) > _MAX_BYTES:
        raise MeshError(f"JBA file {path!r} is over {_MAX_BYTES >> 20} MiB", reason="io")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _Fail(path)(None, f"not UTF-8 text (byte {e.start})") from None
    return parse_jba(text, path, budget)


def parse_jba(text: str, path: str = "<string>", budget: MemoryBudget | None = None) -> GMap:
    """The G-map of a JBA file's text (``path`` names it in messages)."""
    fail = _Fail(path)
    lines = text.splitlines()
    dim, ebds, at = _header(lines, fail)
    n, first = _count(lines, at, fail)
    from gmrules.engine.mesh.build import check_mesh_size

    check_mesh_size(dim, n, f"JBA file {path!r}", budget)
    ids, alphas = _darts(lines, first, n, dim, fail)
    g = GMap.from_alphas(alphas)
    _embeddings(g, lines, first + n, ebds, ids, fail)
    return g


_Ebd = tuple[str, tuple[int, ...], str, int]


def _header(lines: list[str], fail: _Fail) -> tuple[int, list[_Ebd], int]:
    """(dimension, [(name, orbit, Java type, line)], index of the dart-count line)."""
    if not lines or lines[0].strip() != JBA_MAGIC:
        raise fail(1, f"not a JBA file: the first line is not {JBA_MAGIC!r}")
    dim, nbebd, ebds, i, dim_line = None, None, [], 1, 0
    while i < len(lines) and lines[i].split()[:1] in (["version"], ["name"], ["dimension"],
                                                       ["nbebd"], ["ebdid"]):
        key, _, rest = lines[i].strip().partition(" ")
        if key == "dimension":
            dim, dim_line = _int(rest, i + 1, "the dimension", fail), i + 1
        elif key == "nbebd":
            nbebd = _int(rest, i + 1, "the embedding count", fail)
        elif key == "ebdid":
            ebds.append(_ebdid(rest, i + 1, fail))
        i += 1
    if dim is None:
        raise fail(i + 1, "no 'dimension N' line in the header")
    if dim not in (1, 2, 3):
        raise fail(dim_line, f"dimension {dim}: gmrules reads 1-, 2- and 3-G-maps")
    for name, orbit, _, line in ebds:
        if orbit and orbit[-1] > dim:
            raise fail(line, f"embedding {name!r}: 'a{orbit[-1]}' is not an alpha of a "
                             f"{dim}-G-map")
    if nbebd is not None and nbebd != len(ebds):
        raise fail(i, f"'nbebd {nbebd}' but {len(ebds)} 'ebdid' lines")
    return dim, ebds, i


def _int(text: str, line: int, what: str, fail: _Fail) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise fail(line, f"{what} {text.strip()!r} is not an integer") from None


def _ebdid(rest: str, line: int, fail: _Fail) -> _Ebd:
    """``ID NAME <aI, ...> TYPE`` -> (name, orbit, type, line)."""
    head, lt, tail = rest.partition("<")
    inside, gt, jtype = tail.partition(">")
    words = head.split()
    if not lt or not gt or len(words) != 2:
        raise fail(line, "an 'ebdid' line is 'ebdid ID NAME <a1, a2> TYPE'")
    orbit = []
    for item in inside.replace(" ", "").split(","):
        if item == "":
            continue
        if not (item.startswith("a") and item[1:].isdigit()):
            raise fail(line, f"embedding {words[1]!r}: {item!r} is not an alpha (a0, a1...)")
        orbit.append(int(item[1:]))
    return words[1], tuple(sorted(set(orbit))), jtype.strip(), line


def _count(lines: list[str], at: int, fail: _Fail) -> tuple[int, int]:
    """(dart count, index of the first dart line)."""
    words = lines[at].split() if at < len(lines) else []
    if not words:
        raise fail(at + 1, "the file ends before the dart count line")
    n = _int(words[0], at + 1, "the dart count", fail)
    if n < 0:
        raise fail(at + 1, f"negative dart count {n}")
    return n, at + 1


def _darts(lines: list[str], first: int, n: int, dim: int, fail: _Fail
           ) -> tuple[np.ndarray, np.ndarray]:
    """(ids int64 (n,), alphas int32 (dim+1, n) over positions 0..n-1 in file order)."""
    rows = lines[first:first + n]
    if len(rows) < n:
        raise fail(first + len(rows) + 1, f"the file ends after {len(rows)} of its {n} darts "
                                          "(truncated)")
    width = dim + 2
    table = _integers("\n".join(rows))
    if table is None or table.size != n * width:
        raise _bad_dart_line(rows, first, width, fail)
    table = table.reshape(n, width)
    ids, targets = table[:, 0], table[:, 1:].T
    if np.array_equal(ids, np.arange(n)):  # ids 0..n-1 in order: they are the positions
        bad, alphas = (targets < 0) | (targets >= n), targets
    else:
        bad, alphas = _positions(ids, targets, first, fail)
    if bad.any():
        i, k = (int(v[0]) for v in np.nonzero(bad))
        raise fail(first + k + 1, f"dart {ids[k]}: a{i} points to dart {targets[i, k]}, "
                                  "which the file does not have")
    alphas = alphas.astype(np.int32)
    problem = first_violation(alphas, np.ones(n, dtype=bool), np.arange(n))
    if problem is not None:
        what, darts = problem
        k = int(darts[0])
        more = f" (and {darts.size - 1} more darts)" if darts.size > 1 else ""
        raise fail(first + k + 1, f"dart {ids[k]}: {what}{more}: not a G-map")
    return ids, alphas


def _integers(text: str) -> np.ndarray | None:
    """The whitespace-separated integers of ``text`` (int64), parsed in C; a malformed text
    gives fewer numbers than it has words, or None."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy warns when it stops at a malformed word
        try:
            return np.fromstring(text, dtype=np.int64, sep=" ")
        except (ValueError, OverflowError):
            return None


def _positions(ids: np.ndarray, targets: np.ndarray, first: int, fail: _Fail
               ) -> tuple[np.ndarray, np.ndarray]:
    """(targets that name no dart, the targets as positions) for ids in any order."""
    n = ids.size
    order = np.argsort(ids, kind="stable")
    ranked = ids[order]
    dup = np.flatnonzero(ranked[1:] == ranked[:-1])
    if dup.size:
        k = int(order[dup[0] + 1])
        raise fail(first + k + 1, f"dart {ids[k]} appears twice")
    idx = np.minimum(np.searchsorted(ranked, targets), max(n - 1, 0))
    bad = ranked[idx] != targets if n else np.zeros(targets.shape, dtype=bool)
    return bad, order[idx]


def _bad_dart_line(rows: list[str], first: int, width: int, fail: _Fail) -> MeshError:
    """The error of the first malformed dart line (only called on a corrupt file)."""
    for k, row in enumerate(rows):
        words = row.split()
        if len(words) != width or not all(w.lstrip("-").isdigit() for w in words):
            return fail(first + k + 1, f"a dart line is its id and {width - 1} alphas "
                                       f"({width} integers), not {row.strip()!r}")
    return fail(first + 1, "malformed dart lines")


# ------------------------------------------------------------------------ embeddings


def _embeddings(g: GMap, lines: list[str], at: int, ebds: list, ids: np.ndarray,
                fail: _Fail) -> None:
    """Read the embedding sections from line index ``at`` on and attach the kept ones."""
    declared = {name: (orbit, jtype, line) for name, orbit, jtype, line in ebds}
    skipped, seen = [], set()
    while at < len(lines):
        words = lines[at].split()
        if not words:
            at += 1
            continue
        if words[0] not in declared or len(words) != 2 or not words[1].isdigit():
            raise fail(at + 1, f"expected an embedding section 'NAME COUNT' (declared: "
                               f"{', '.join(declared) or 'none'}), not {lines[at].strip()!r}")
        name, count = words[0], int(words[1])
        if name in seen:
            raise fail(at + 1, f"embedding {name!r} has two sections")
        seen.add(name)
        orbit, jtype, _ = declared[name]
        body = lines[at + 1:at + 1 + 2 * count]
        if len(body) < 2 * count:
            raise fail(at + 1 + len(body) + 1, f"the file ends inside the values of "
                                               f"{name!r} (truncated)")
        gtype = gmrules_type(jtype)
        if gtype is None:
            skipped.append(f"{name} ({jtype or 'no type'})")
        else:
            _attach(g, name, orbit, gtype, body, at + 2, ids, fail)
        at += 1 + 2 * count
    if "pos" not in g.embeddings:
        raise fail(None, f"no point embedding: gmrules needs one named "
                         f"{' or '.join(POINT_NAMES)} of a 3D vector type on the vertex orbit")
    if skipped:
        warnings.warn(MeshWarning(f"{fail.path}: embeddings of types gmrules does not hold "
                                  f"were skipped: {', '.join(skipped)}", "jba-skipped", []),
                      stacklevel=4)


def _attach(g: GMap, name: str, orbit: tuple[int, ...], gtype: str, body: list[str],
            line0: int, ids: np.ndarray, fail: _Fail) -> None:
    """Attach one embedding from its ``2·count`` body lines (``line0``: 1-based line of the
    first darts line)."""
    dart_rows, value_rows = body[0::2], body[1::2]
    groups, darts = _groups(dart_rows, line0, ids, fail)
    values = _values(value_rows, gtype, line0 + 1, name, fail)
    per_dart = np.full(g.size, -1, dtype=np.int64)
    twice = np.bincount(darts, minlength=g.size)[darts] > 1
    if twice.any():
        d = darts[np.flatnonzero(twice)[0]]
        raise fail(line0, f"embedding {name!r}: dart {ids[d]} has two values")
    per_dart[darts] = groups
    point = name in POINT_NAMES and gtype == "vec3" and "pos" not in g.embeddings
    store = _store_orbit(g, orbit, per_dart, values, name, point, ids, fail)
    index = g.cell_index(store)
    cell_value = np.full(index.count, -1, dtype=np.int64)
    listed = per_dart >= 0
    cell_value[index.labels[listed]] = per_dart[listed]
    if point and (cell_value < 0).any():
        rep = int(index.reps[np.flatnonzero(cell_value < 0)[0]])
        raise fail(None, f"embedding {name!r}: the vertex of dart {ids[rep]} has no position")
    emb = g.add_embedding("pos" if point else name, gtype, store)
    have = cell_value >= 0
    emb.values[have] = values[cell_value[have]]


def _groups(rows: list[str], line0: int, ids: np.ndarray, fail: _Fail
            ) -> tuple[np.ndarray, np.ndarray]:
    """(group of each listed dart, dart position) of the dart lines of one embedding: the
    lines are parsed at once, -1 between two lines and -2 at the end (ids are >= 0)."""
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    nums = _integers("\n-1\n".join(rows) + "\n-2")
    if nums is None or nums.size == 0 or nums[-1] != -2 or \
            int(np.count_nonzero(nums == -1)) != len(rows) - 1:
        k = next((k for k, r in enumerate(rows) if not all(w.isdigit() for w in r.split())),
                 0)
        raise fail(line0 + 2 * k, f"a line of darts holds dart ids, not {rows[k].strip()!r}")
    nums = nums[:-1]
    sep = nums == -1
    group, listed = np.cumsum(sep)[~sep], nums[~sep]
    n = ids.size
    if np.array_equal(ids, np.arange(n)):
        bad, pos = (listed < 0) | (listed >= n), listed
    else:
        order = np.argsort(ids, kind="stable")
        ranked = ids[order]
        idx = np.minimum(np.searchsorted(ranked, listed), max(n - 1, 0))
        bad = ranked[idx] != listed if n else np.ones(listed.shape, dtype=bool)
        pos = order[idx]
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise fail(line0 + 2 * int(group[k]), f"dart {listed[k]} is not in the file")
    return group, pos


def _values(rows: list[str], gtype: str, line0: int, name: str, fail: _Fail) -> np.ndarray:
    """The values (count, *item shape) of one embedding's value lines."""
    width = _WIDTH[gtype]
    text = "\n".join(rows)
    if gtype == "bool":
        flat = np.char.lower(np.array(text.split(), dtype=str))
        arr = flat == "true" if np.isin(flat, ["true", "false"]).all() else None
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns when it stops at a malformed word
            arr = np.fromstring(text + "\n-2", dtype=np.float64 if gtype != "int" else
                                np.int64, sep=" ")
        arr = arr[:-1] if arr.size and arr[-1] == -2 else None
    if arr is None or arr.size != width * len(rows) or \
            (gtype != "bool" and not np.isfinite(arr).all()):
        k = next((k for k, r in enumerate(rows) if len(r.split()) != width or
                  not np.isfinite(_floats(r)).all()), 0)
        raise fail(line0 + 2 * k, f"embedding {name!r}: a {gtype} value is {width} finite "
                                  f"number(s), not {rows[k].strip()!r}")
    return arr.reshape((len(rows), 3, 3) if gtype == "mat3" else
                       (len(rows), 3) if gtype == "vec3" else (len(rows),))


def _floats(row: str) -> np.ndarray:
    """The numbers of one value line (nan for a word that is not one; error path only)."""
    out = []
    for w in row.split():
        try:
            out.append(float(w))
        except ValueError:
            out.append(float("nan"))
    return np.array(out)


def _store_orbit(g: GMap, orbit: tuple[int, ...], per_dart: np.ndarray, values: np.ndarray,
                 name: str, point: bool, ids: np.ndarray, fail: _Fail) -> tuple[int, ...]:
    """The orbit to keep an embedding on: its own, or the cell orbit holding it when every
    value agrees over each cell (pos must end on the vertex orbit)."""
    if g.size == 0:
        return g.orbit_type("vertex") if point else orbit
    sub = g.cell_index(orbit).labels
    bad = ((per_dart >= 0) & (per_dart != _spread(per_dart, sub)))
    if bad.any():
        d = int(np.flatnonzero(bad)[0])
        raise fail(None, f"embedding {name!r}: one {_orbit_text(orbit)} orbit (dart "
                         f"{ids[d]}) holds two values")
    cells = [c for c in CELL_ORBITS[g.dim].values() if set(orbit) <= set(c)]
    if point:
        cells = [g.orbit_type("vertex")]
    for cell in sorted(cells, key=len):
        if cell == orbit:
            return cell
        labels = g.cell_index(cell).labels
        vals = np.where(per_dart[:, None] >= 0, values.reshape(len(values), -1)[per_dart],
                        np.nan) if values.size else np.zeros((g.size, 0))
        if _agree(vals, labels):
            return cell
    if point:
        raise fail(None, f"embedding {name!r} is on {_orbit_text(orbit)} and differs "
                         "between the darts of one vertex: gmrules keeps positions on vertices")
    return orbit


def _spread(per_dart: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per dart, the largest group listed in its cell (-1 when none)."""
    best = np.full(int(labels.max()) + 1 if labels.size else 0, -1, dtype=np.int64)
    np.maximum.at(best, labels, per_dart)
    return best[labels]


def _agree(vals: np.ndarray, labels: np.ndarray) -> bool:
    """Whether the listed values (nan: none) agree over each cell of ``labels``."""
    if vals.shape[1] == 0:
        return True
    count = int(labels.max()) + 1
    filled = np.where(np.isnan(vals), -np.inf, vals)
    hi = np.full((count, vals.shape[1]), -np.inf)
    np.maximum.at(hi, labels, filled)
    lo = np.full((count, vals.shape[1]), np.inf)
    np.minimum.at(lo, labels, np.where(np.isnan(vals), np.inf, vals))
    listed = ~np.isnan(vals[:, 0])
    return bool((hi[labels[listed]] == lo[labels[listed]]).all())


def _orbit_text(orbit: tuple[int, ...]) -> str:
    return "<" + ", ".join(f"a{a}" for a in orbit) + ">"


# ----------------------------------------------------------------------------- write


def jba_text(gmap: GMap) -> str:
    """The JBA text of a G-map: its alive darts renumbered 0..n-1 in order, then every
    embedding (``bool int float vec3 mat3``) on its orbit, ``pos`` first.  It starts with
    :data:`~gmrules.engine.mesh.files.JBA_HEAD` (the modeler name ``gmrules``), and the
    integer after the dart count is written as 0."""
    g = gmap
    darts = g.darts()
    new = np.full(g.size, -1, dtype=np.int64)
    new[darts] = np.arange(darts.size)
    table = np.vstack([np.arange(darts.size), new[g.alphas[:, darts]]]).T
    names = sorted(g.embeddings, key=lambda n: (n != "pos", n))
    head = [JBA_HEAD.decode().rstrip("\n"), f"dimension {g.dim}", f"nbebd {len(names)}"]
    head += [f"ebdid {i} {n} {_orbit_text(g.embeddings[n].orbit)} "
             f"{WRITE_TYPES[g.embeddings[n].type]}" for i, n in enumerate(names)]
    head.append(f"{darts.size} 0")
    row = " ".join(["%d"] * table.shape[1]) + "\n"
    parts = ["\n".join(head), "\n", (row * table.shape[0]) % tuple(table.ravel().tolist())]
    for n in names:
        parts.append(_section(g, n, darts))
    return "".join(parts)


_VALUE_FORMAT = {"bool": "%s", "int": "%d", "float": "%r"}
"""printf format of one value component (``%r`` of a Python float: the shortest text that
reads back to the same double)."""


def _section(g: GMap, name: str, darts: np.ndarray) -> str:
    """``NAME COUNT`` then, per cell, a line of its darts and a line of its value.

    The text is one ``%`` formatting of a format string assembled from pieces (``"%d "``
    per dart, the value's format per cell) with the darts and values in the same order,
    so that no Python loop runs per dart or per cell."""
    emb = g.embedding(name)
    labels = emb.labels[darts]
    order = np.argsort(labels, kind="stable")
    cells, first = np.unique(labels[order], return_index=True)
    n, k, w = order.size, cells.size, _WIDTH[emb.type]
    if k == 0:
        return f"{name} 0\n"
    last = np.append(first[1:], n) - 1
    cell_of = np.repeat(np.arange(k), last - first + 1)  # the cell of each sorted dart
    one = _VALUE_FORMAT.get(emb.type, "%r")
    fmts = np.empty(n + k, dtype=object)
    dart_fmt = np.full(n, "%d ", dtype=object)
    dart_fmt[last] = "%d \n"
    fmts[np.arange(n) + cell_of] = dart_fmt
    fmts[last + np.arange(1, k + 1)] = " ".join([one] * w) + "\n"
    values = emb.values[cells].reshape(k, w)
    if emb.type == "bool":
        values = np.array(["false", "true"], dtype=object)[values.astype(np.int64)]
    args = np.empty(n + k * w, dtype=object)
    args[np.arange(n) + cell_of * w] = order.tolist()  # the new id of a dart is its index
    at = (last + 1 + np.arange(k) * w)[:, None] + np.arange(w)
    args[at.ravel()] = values.ravel().tolist()
    return f"{name} {k}\n" + "".join(fmts.tolist()) % tuple(args.tolist())


def write_jba(gmap: GMap, path: str | os.PathLike, overwrite: bool = False) -> str:
    """Write a G-map as a JBA file, atomically (see
    :func:`~gmrules.engine.mesh.files.atomic_write`).  Returns the path."""
    path = os.fspath(path)
    text = jba_text(gmap)

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    atomic_write(path, write, "output", overwrite)
    return path
