"""Jerboa editor files (``.jme``, XML) translated into `.rules` topological rules.

A JME file holds one modeler: its dimension, its embeddings (name, Java type, orbit) and
its rules.  Each rule has a left and a right graph of nodes (a name, an orbit label such as
``0,1`` or ``0,-1``, ``HOOK`` on the left for the hooks) and arcs (``<arc dim a b>``,
``<arcloop dim node>`` for a loop), which are the row semantics of DESIGN.md §3.1: a
node's label is its implicit arcs, ``-1`` is ``_``, an arc is an explicit arc.  They are
translated one to one:

=========================================  ===========================================
JME                                        `.rules`
=========================================  ===========================================
``<modeler dimension="3">``                ``gmap 3``
``<embedding name="m" type="..Double"      ``embedding m : float on <a1,a2,a3>``
orbit="1,2,3">``                           (in ``embeddings.rules``; ``pos`` is std/base's)
hook ``n0`` with ``orbit="0,1"``           ``rule r(n0: <a0,a1>)``
node ``n1`` with ``orbit="0,-1"``          ``n1:<a0,_>``
``<arc dim="2" a="n0" b="n1">``            ``n0 -a2- n1``
``<arcloop dim="3" node="n1">``            ``n1 -a3- n1``
``<expr ebd="pos">return ...;</expr>``     a commented stub (the embedding's default)
=========================================  ===========================================

Java cannot be translated: an embedding expression becomes a comment holding its code and
a commented assignment of the default, a precondition a comment (the rule is applied without
it), and each one is listed in :attr:`JmeImport.java` for the caller's warning.  A rule
with no hook (one that creates darts from nothing) has no `.rules` form: it is listed in
:attr:`JmeImport.skipped`.  ``gmrules check`` then gives the topological verdicts.

The file is hostile input: a DOCTYPE or ENTITY declaration is refused before parsing (no
entity is ever expanded), the size is limited, and every problem is a :class:`JmeError`.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from gmrules.rules.errors import GmrulesError
from gmrules.rules.java_types import POINT_NAMES, gmrules_type

__all__ = ["EMBEDDINGS_FILE", "MAX_BYTES", "JavaCode", "JmeError", "JmeImport", "JmeRule",
           "read_jme", "translate_jme"]

MAX_BYTES = 64 << 20
"""The largest JME file read (64 MiB)."""

EMBEDDINGS_FILE = "embeddings.rules"
"""The file of the modeler's embeddings, which every translated rule ``use``\\ s."""

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_DECLARATION = re.compile(rb"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)
_DEFAULTS = {"vec3": "vec3(0, 0, 0)", "float": "0.0", "int": "0", "bool": "false",
             "mat3": "mat3(vec3(0, 0, 0), vec3(0, 0, 0), vec3(0, 0, 0))"}


class JmeError(GmrulesError):
    """A JME file that cannot be translated (not XML, a DOCTYPE, a malformed rule)."""


@dataclass(frozen=True)
class JavaCode:
    """Java found in the file and left untranslated.

    Attributes:
        rule: the rule it belongs to.
        what: ``"n3.pos"`` for an embedding expression, ``"precondition"``, ``"midprocess"``...
        code: the Java text.
    """

    rule: str
    what: str
    code: str


@dataclass(frozen=True)
class JmeRule:
    """One translated rule: its `.rules` name, the JME name and the file's text."""

    name: str
    jme_name: str
    text: str


@dataclass
class JmeImport:
    """A translated modeler.

    Attributes:
        modeler: the modeler's name.
        dim: its dimension (the ``gmap N`` of every rule file).
        embeddings: the text of :data:`EMBEDDINGS_FILE`.
        rules: the translated rules, in file order.
        java: every piece of Java left as a comment.
        skipped: ``(rule, why)`` of the rules not translated.
        notes: other changes (renamed names, embeddings of unknown types).
    """

    modeler: str
    dim: int
    embeddings: str
    rules: list[JmeRule] = field(default_factory=list)
    java: list[JavaCode] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- reading


def read_jme(path: str | os.PathLike) -> JmeImport:
    """Read and translate a JME file (see :func:`translate_jme`).

    Raises:
        JmeError: not a regular file, too large, or any problem of :func:`translate_jme`.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise JmeError(f"JME file {path!r} does not exist or is not a regular file")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise JmeError(f"cannot read JME file {path!r}: {e.strerror or e}") from e
    if len(data) > MAX_BYTES:
        raise JmeError(f"JME file {path!r} is over {MAX_BYTES >> 20} MiB")
    return translate_jme(data, path)


def _parse_xml(data: bytes, path: str) -> ET.Element:
    """The root element; refuses DOCTYPE/ENTITY declarations and anything not UTF-8."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise JmeError(f"JME file {path}: not UTF-8 text (byte {e.start}); Jerboa writes "
                       "UTF-8") from None
    found = _DECLARATION.search(data)
    if found:
        line = data.count(b"\n", 0, found.start()) + 1
        kind = found.group(1).decode().upper()
        raise JmeError(f"JME file {path}:{line}: {'an' if kind == 'ENTITY' else 'a'} {kind} "
                       "declaration: gmrules reads no DTD and expands no entity; remove it")
    try:
        return ET.fromstring(data)
    except ET.ParseError as e:
        line, col = e.position
        raise JmeError(f"JME file {path}:{line}:{col + 1}: not well-formed XML "
                       f"({str(e).split(':')[0]})") from None


def translate_jme(data: bytes | str, path: str = "<string>") -> JmeImport:
    """Translate a JME file's content into `.rules` texts.

    Raises:
        JmeError: not well-formed XML, a DOCTYPE/ENTITY declaration, no ``<modeler>``, a
            dimension other than 1..3, a malformed node or arc (naming the rule).
    """
    raw = data.encode("utf-8") if isinstance(data, str) else data
    root = _parse_xml(raw, path)
    modeler = root if root.tag == "modeler" else root.find("modeler")
    if modeler is None:
        raise JmeError(f"JME file {path}: no <modeler> element (is it a Jerboa editor file?)")
    name = modeler.get("name", "modeler")
    try:
        dim = int(modeler.get("dimension", ""))
    except ValueError:
        dim = -1
    if dim not in (1, 2, 3):
        raise JmeError(f"JME file {path}: modeler {name!r} has dimension "
                       f"{modeler.get('dimension')!r}; gmrules rules are for 1-, 2- and "
                       "3-G-maps")
    out = JmeImport(name, dim, "")
    names = _Names(out.notes)
    types = _embeddings(modeler, path, out, names)
    for elem in modeler.iterfind("rules/rule"):
        _rule(elem, path, dim, types, names, out)
    return out


# ------------------------------------------------------------------------ embeddings


def _orbit_items(text: str, where: str) -> list[int | None]:
    """``"0,-1,2"`` -> ``[0, None, 2]``; ``""`` -> ``[]``."""
    items: list[int | None] = []
    for word in text.replace(" ", "").split(","):
        if word == "":
            continue
        try:
            value = int(word)
        except ValueError:
            raise JmeError(f"{where}: orbit {text!r} holds {word!r}, not an alpha index "
                           "or -1") from None
        items.append(None if value < 0 else value)
    return items


def _orbit_text(items: list[int | None]) -> str:
    return "<" + ",".join("_" if a is None else f"a{a}" for a in items) + ">"


def _embeddings(modeler: ET.Element, path: str, out: JmeImport, names: _Names
                ) -> dict[str, tuple[str, str] | None]:
    """Fill ``out.embeddings``; returns JME name -> (`.rules` name, type) or None."""
    lines = [f"# The embeddings of the Jerboa modeler {out.modeler!r} "
             f"({os.path.basename(path)}),",
             "# written by gmrules import-jme.  pos is std/base's.", 'use "std/base"']
    types: dict[str, tuple[str, str] | None] = {}
    taken = {"pos"}
    vertex = list(range(1, out.dim + 1))
    for emb in modeler.iterfind("embeddings/embedding"):
        jname, jtype = emb.get("name", ""), emb.get("type", "")
        gtype = gmrules_type(jtype)
        orbit = _orbit_items(emb.get("orbit", ""), f"JME file {path}: embedding {jname!r}")
        if gtype is None:
            types[jname] = None
            out.notes.append(f"embedding {jname!r} ({jtype or 'no type'}) is not declared: "
                             "gmrules holds bool, int, float, vec3 and mat3 values")
            continue
        point = jname in POINT_NAMES and gtype == "vec3" and orbit == vertex
        if jname == "pos" or (point and "pos" not in [t[0] for t in types.values() if t]):
            types[jname] = ("pos", "vec3")
            if not point or jname != "pos":
                out.notes.append(f"embedding {jname!r} ({jtype} on {_orbit_text(orbit)}) "
                                 "is std/base's pos, a vec3 on vertices")
            continue
        rname = names.identifier(jname, "embedding", taken)
        types[jname] = (rname, gtype)
        if None in orbit:
            raise JmeError(f"JME file {path}: embedding {jname!r} has -1 in its orbit")
        lines.append(f"embedding {rname} : {gtype} on {_orbit_text(orbit)}")
    out.embeddings = "\n".join(lines) + "\n"
    return types


# ----------------------------------------------------------------------------- names


class _Names:
    """Valid, non-reserved identifiers for the file's names (renamings noted)."""

    def __init__(self, notes: list[str]) -> None:
        self.notes = notes

    def identifier(self, name: str, what: str, taken: set[str] | None = None) -> str:
        from gmrules.rules.parser import KEYWORDS

        base = re.sub(r"[^A-Za-z0-9_]", "_", name) or "x"
        if not _NAME.fullmatch(base) or base in KEYWORDS:
            base = f"j_{base}"
        got, k = base, 1
        while taken is not None and got in taken:
            k += 1
            got = f"{base}_{k}"
        if taken is not None:
            taken.add(got)
        if got != name:
            self.notes.append(f"{what} {name!r} is named {got!r}")
        return got


# ----------------------------------------------------------------------------- rules


@dataclass
class _Node:
    name: str
    label: list[int | None]
    hook: bool
    exprs: list[tuple[str, str]]


def _side(elem: ET.Element | None, where: str, rename: _Rename
          ) -> tuple[list[_Node], list[tuple[str, int, str]]]:
    """The nodes and arcs ``(a, dim, b)`` of one side (a loop has ``a == b``)."""
    if elem is None:
        return [], []
    nodes = []
    for n in elem.iterfind("nodes/node"):
        jname = n.get("name", "")
        nodes.append(_Node(rename(jname), _orbit_items(n.get("orbit", ""),
                                                       f"{where}: node {jname!r}"),
                           n.get("kind", "").upper() == "HOOK",
                           [(e.get("ebd", ""), e.text or "") for e in n.iterfind("expr")]))
    known = {n.name for n in nodes}
    arcs = []
    holder = elem.find("arcs")
    for a in holder if holder is not None else []:
        if a.tag not in ("arc", "arcloop"):
            continue
        ends = (a.get("a"), a.get("b")) if a.tag == "arc" else (a.get("node"), a.get("node"))
        try:
            dim = int(a.get("dim", ""))
        except ValueError:
            raise JmeError(f"{where}: an {a.tag} has dim {a.get('dim')!r}") from None
        x, y = (rename(e) if e is not None else "" for e in ends)
        for end, jname in zip((x, y), ends, strict=True):
            if end not in known:
                raise JmeError(f"{where}: an {a.tag} names node {jname!r}, which this side "
                               "does not have")
        arcs.append((x, dim, y))
    return nodes, arcs


class _Rename:
    """JME node name -> `.rules` name, the same on both sides of one rule."""

    def __init__(self, names: _Names, where: str) -> None:
        self.names, self.where, self.map, self.taken = names, where, {}, set()

    def __call__(self, jname: str) -> str:
        if jname not in self.map:
            self.map[jname] = self.names.identifier(jname, f"{self.where}: node", self.taken)
        return self.map[jname]


def _rule(elem: ET.Element, path: str, dim: int, types: dict[str, tuple[str, str] | None],
          names: _Names, out: JmeImport) -> None:
    """Translate one ``<rule>`` into ``out.rules`` (or ``out.skipped``)."""
    jname = elem.get("name", "rule")
    where = f"JME file {path}: rule {jname!r}"
    taken = {r.name for r in out.rules} | {EMBEDDINGS_FILE[:-len(".rules")]}
    rname = names.identifier(jname, "rule", taken)
    rename = _Rename(names, f"rule {jname!r}")
    left, left_arcs = _side(elem.find("left"), where, rename)
    right, right_arcs = _side(elem.find("right"), where, rename)
    hooks = _hooks(elem, left, rename)
    if not hooks:
        why = "it has no hook (it creates darts from nothing); gmrules rules match a hook"
        out.skipped.append((jname, why))
        return
    java = [JavaCode(jname, tag, (elem.findtext(tag) or "").strip())
            for tag in ("precondition", "midprocess", "preprocess", "postprocess")]
    java = [j for j in java if j.code]
    body = [f"# {jname}: translated from the Jerboa modeler {out.modeler!r} "
            f"({os.path.basename(path)}),", "# written by gmrules import-jme.",
            f"gmap {dim}", f'use "{EMBEDDINGS_FILE[:-len(".rules")]}"', ""]
    for j in java:
        body += [f"# {j.what} (Java, not translated: the rule is applied without it):",
                 *_comment(j.code, "")]
    header = ", ".join(f"{h.name}: {_orbit_text(h.label)}" for h in hooks)
    body.append(f"rule {rname}({header}) {{")
    body += _graph("left", left, left_arcs, {h.name for h in hooks})
    body += _graph("right", right, right_arcs, set())
    kept = {n.name for n in left}
    for node in right:
        for ebd, code in node.exprs:
            what = f"{node.name}.{ebd}"
            body += _stub(node.name, ebd, code, types.get(ebd), node.name in kept)
            java.append(JavaCode(jname, what, code.strip()))
    body.append("}")
    out.java += java
    out.rules.append(JmeRule(rname, jname, "\n".join(body) + "\n"))


def _hooks(elem: ET.Element, left: list[_Node], rename: _Rename) -> list[_Node]:
    """The left nodes marked HOOK, in the order of ``<paramstopo>`` (else file order)."""
    order = {}
    for p in elem.iterfind("paramstopo/paramtopo"):
        try:
            order[rename(p.get("name", ""))] = int(p.get("order", ""))
        except ValueError:
            continue
    hooks = [n for n in left if n.hook]
    return sorted(hooks, key=lambda n: order.get(n.name, len(order) + hooks.index(n)))


def _graph(side: str, nodes: list[_Node], arcs: list[tuple[str, int, str]],
           hooks: set[str]) -> list[str]:
    """``left { ... }`` / ``right { ... }``: every node once with its label, then the arcs."""
    if not nodes:
        return [f"    {side} {{ }}"]
    decls = " ".join(n.name if n.name in hooks else f"{n.name}:{_orbit_text(n.label)}"
                     for n in nodes)
    lines = [f"    {side} {{", f"        {decls}"]
    lines += [f"        {a} -a{d}- {b}" for a, d, b in arcs]
    return [*lines, "    }"]


def _comment(code: str, indent: str = "    ") -> list[str]:
    """Java text as comment lines (control characters shown as ``?``)."""
    clean = re.sub("[\x00-\x08\x0b-\x1f\x7f\x85\u2028\u2029]", "?",
                   code.strip().replace("\r\n", "\n"))
    return [f"{indent}#     {line}".rstrip() for line in clean.split("\n")]


def _stub(node: str, ebd: str, code: str, known: tuple[str, str] | None, preserved: bool
          ) -> list[str]:
    """The stub of one Java embedding expression: its code as a comment, then the default.

    On a node of the left graph the default is the node's own value before the rule,
    written out (``n0.pos = n0.pos``), so that an orbit the rule merges has the expression
    the checker asks for; on a new node it is the embedding's declared default, left as a
    comment (the checker's warning says which orbits get it)."""
    if known is None:
        return [f"    # {node}.{ebd}: a Java expression, not translated ({ebd} is not "
                "declared: its Java type is not one gmrules holds):", *_comment(code)]
    if preserved:
        return [f"    # {node}.{ebd}: a Java expression, not translated; {node} keeps its "
                "value before the rule:", *_comment(code),
                f"    {node}.{known[0]} = {node}.{known[0]}"]
    return [f"    # {node}.{ebd}: a Java expression, not translated; the embedding's "
            "default applies:", *_comment(code), f"    # {node}.{known[0]} = "
            f"{_DEFAULTS[known[1]]}"]
