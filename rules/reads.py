"""Which embeddings an expression reads, from its AST (for the scheduler's read sets)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from gmrules.rules import ast

__all__ = ["expr_reads", "reads_only_own", "walk"]


def walk(expr: ast.Expr) -> Iterator[ast.Expr]:
    """Every sub-expression of ``expr``, itself included (iterative: no recursion limit)."""
    stack: list[ast.Expr] = [expr]
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, ast.Attr | ast.OrbitSel):
            stack.append(n.base)
        elif isinstance(n, ast.Call):
            stack.extend(n.args)
            stack.extend(v for _, v in n.kwargs)
        elif isinstance(n, ast.BinOp):
            stack.extend((n.left, n.right))
        elif isinstance(n, ast.UnaryOp):
            stack.append(n.operand)
        elif isinstance(n, ast.Tuple):
            stack.extend(n.items)


def expr_reads(expr: ast.Expr | None, embeddings: Iterable[str], whole: bool = False
               ) -> set[str]:
    """Embeddings an expression reads: ``x.name`` (and bare names too when ``whole``, as in a
    whole-embedding assignment)."""
    if expr is None:
        return set()
    names = set(embeddings)
    out: set[str] = set()
    for n in walk(expr):
        if isinstance(n, ast.Attr) and n.name in names:
            out.add(n.name)
        elif whole and isinstance(n, ast.Name) and n.id in names:
            out.add(n.id)
    return out


def reads_only_own(expr: ast.Expr, var: str, variables: Iterable[str],
                   embeddings: Iterable[str]) -> bool:
    """Whether ``expr`` reads, of the dart variables, only ``var``'s own embeddings.

    True when every use of a name in ``variables`` is ``var.emb`` with ``emb`` an embedding
    (``n0.strain > 0.25``, ``n0.pos.y``, parameters and constants anywhere); False for
    another variable (``n1.pos``), an alpha step (``n0.a2.pos``), an orbit (``n0.<a0,a1>``)
    or a bare ``var``.  Such an expression has, in every row, the value it has at the row's
    ``var`` dart alone.
    """
    names, embs = set(variables), set(embeddings)
    own: set[int] = set()
    for n in walk(expr):  # an Attr comes before its base
        if isinstance(n, ast.Attr) and isinstance(n.base, ast.Name) and n.base.id in names:
            if n.base.id != var or n.name not in embs:
                return False
            own.add(id(n.base))
        elif isinstance(n, ast.Name) and n.id in names and id(n) not in own:
            return False
    return True
