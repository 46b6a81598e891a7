"""Hostile input to the language side: planted caches, odd paths, special files, odd line
ends, huge literals and deep nesting.  Every case is a clean ``GmrulesError`` (or a clean
parse), never a hang, a traceback or code run from a file someone else could write."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from gmrules.engine.cli import main
from gmrules.rules import loader
from gmrules.rules.check import check_text
from gmrules.rules.errors import RulesSyntaxError
from gmrules.rules.loader import LoadError, load
from gmrules.rules.parser import parse

# -------------------------------------------------------------------- grammar cache

_PARSE_WITH_PICKLE_WATCHED = """
import pickle, sys
calls = []
def watched(*args, **kwargs):
    calls.append(1)
    raise RuntimeError("unpickled")
pickle.load = pickle.loads = watched
from gmrules.rules.parser import parse
parse("gmap 2\\nparam a = 1")
print(len(calls))
"""


class _Planted:
    """A pickle that creates a file when it is loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.marker}",))


def test_the_parser_neither_writes_nor_unpickles_a_cache_in_the_temp_folder(
        tmp_path: Path) -> None:
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    marker = tmp_path / "planted-code-ran"
    for _ in range(2):  # the second run would find what the first left
        out = subprocess.run([sys.executable, "-c", _PARSE_WITH_PICKLE_WATCHED], env=env,
                             capture_output=True, text=True, timeout=60, check=True)
        assert out.stdout.strip() == "0"
        for left in tmp_path.glob(".lark*"):  # plant code where a cache was left
            left.write_bytes(pickle.dumps(_Planted(marker)))
    assert not list(tmp_path.glob(".lark*"))
    assert not marker.exists()


# ----------------------------------------------------------------------- NUL bytes

def test_nul_in_a_use_path_is_an_error_at_the_use(tmp_path: Path) -> None:
    diags = check_text('gmap 1\nuse "std/mass\0spring"\n', str(tmp_path / "a.rules"))
    assert [(d.line, d.code) for d in diags] == [(2, "E-use-nul")]


def test_nul_in_the_main_path_is_a_load_error() -> None:
    with pytest.raises(LoadError) as err:
        load("scene\0.rules")
    assert "NUL" in err.value.diagnostic.message
    assert err.value.file == "scene\\0.rules"


# ------------------------------------------------------------------- special files

def _run_bounded(fn: object, seconds: float = 10.0) -> object:
    """Run ``fn()`` in a thread; fail (instead of hanging the suite) past ``seconds``."""
    box: dict[str, object] = {}

    def target() -> None:
        try:
            box["value"] = fn()  # type: ignore[operator]
        except BaseException as exc:
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "reading the file did not finish"
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return box.get("value")


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_use_of_a_symlink_to_a_device_is_an_error(tmp_path: Path, device: str) -> None:
    if not os.path.exists(device):
        pytest.skip(f"no {device}")
    (tmp_path / "lib.rules").symlink_to(device)
    main_file = tmp_path / "a.rules"
    main_file.write_text('gmap 1\nuse "lib"\n')
    diags = _run_bounded(lambda: check_text(main_file.read_text(), str(main_file)))
    assert [(d.line, d.code) for d in diags] == [(2, "E-use-unreadable")]  # type: ignore[attr-defined]
    assert "not a regular file" in diags[0].message  # type: ignore[index]


def test_use_of_a_fifo_is_an_error_not_a_hang(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "lib.rules")
    main_file = tmp_path / "a.rules"
    main_file.write_text('gmap 1\nuse "lib"\n')
    diags = _run_bounded(lambda: check_text(main_file.read_text(), str(main_file)))
    assert [d.code for d in diags] == ["E-use-unreadable"]  # type: ignore[attr-defined]


def test_a_fifo_given_on_the_command_line_is_an_error(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    os.mkfifo(tmp_path / "scene.rules")
    rc = _run_bounded(lambda: main(["check", str(tmp_path / "scene.rules")]))
    assert rc == 1
    assert "not a regular file" in capsys.readouterr().out


def test_a_file_over_the_size_limit_is_not_read_whole(tmp_path: Path) -> None:
    big = tmp_path / "big.rules"
    big.write_bytes(b"#" * 2000)
    assert loader.read_source(big, limit=2000) == b"#" * 2000
    with pytest.raises(OSError, match="larger than"):
        loader.read_source(big, limit=1999)


# ---------------------------------------------------------------------- line ends

def test_cr_only_line_ends_separate_lines() -> None:
    f = parse("gmap 1\r# a comment\rembedding q : float on vertex\rparam a = 1\r")
    assert len(f.decls) == 3
    with pytest.raises(RulesSyntaxError) as err:
        parse("gmap 1\r# a comment\rparam a = \r")
    assert (err.value.line, err.value.code) == (3, "E-syntax")


def test_crlf_and_cr_give_the_same_positions() -> None:
    text = "gmap 1\nembedding q : float on vertex\nattribute a(v: vertex) { v.q = x }\n"
    got = [[(d.line, d.col, d.code) for d in check_text(text.replace("\n", end))]
           for end in ("\n", "\r\n", "\r")]
    assert got[0] == got[1] == got[2] == [(3, 32, "E-unknown-name")]


# ---------------------------------------------------------------------- literals

@pytest.mark.parametrize("literal", ["9223372036854775808", "99999999999999999999", "1e400"])
def test_a_literal_too_large_for_64_bits_is_an_error_where_it_is(literal: str) -> None:
    diags = check_text(f"gmap 1\nembedding k : int on vertex\n\nparam p = 1 + {literal}\n")
    assert [(d.line, d.col, d.code) for d in diags] == [(4, 15, "E-number-range")]


def test_the_largest_int_literal_is_fine() -> None:
    assert parse("param p = 9223372036854775807").decls[0].params[0].value.value == 2**63 - 1


# ------------------------------------------------------------------- deep nesting

@pytest.mark.parametrize("nested", [
    "f(" * 300 + "1" + ")" * 300,
    "x" + ".a0" * 300,
    "(1," * 300 + "1" + ")" * 300,
    "vec3(" * 300 + "1" + ",1,1)" * 300,
])
def test_too_deep_nesting_is_reported_on_its_line(nested: str) -> None:
    with pytest.raises(RulesSyntaxError) as err:
        parse("gmap 1\n\nparam a = " + nested + "\n")
    assert err.value.code == "E-too-deep"
    assert err.value.line == 3
    assert err.value.col > 1


# ------------------------------------------------------------------ huge programs

def test_a_chain_of_many_parameters_is_checked_in_linear_time() -> None:
    """20,000 parameters, each naming the one before: the cycle check walks the graph once
    (following every chain from every parameter took minutes)."""
    from gmrules.rules import ast as rules_ast
    from gmrules.rules.check import _param_cycles
    from gmrules.rules.symbols import Symbols

    n = 20_000
    symbols = Symbols()
    one = rules_ast.Num(1, "1")
    for i in range(1, n):
        before = rules_ast.Name(f"p{i - 1}")
        symbols.params[f"p{i}"] = rules_ast.Param(f"p{i}", rules_ast.BinOp("+", before, one))
    # and one cycle through them all
    symbols.params["p0"] = rules_ast.Param("p0", rules_ast.Name(f"p{n - 1}"))
    t0 = time.perf_counter()
    bad = _param_cycles(symbols)
    assert time.perf_counter() - t0 < 5.0
    assert len(bad) == n and len(symbols.diagnostics) == n


def test_each_rule_looks_at_each_orbit_type_once_not_at_each_embedding(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The embedding checks of a topological rule cost the orbit types in use, not the
    embeddings declared: a program of N rules and N embeddings was checked in N² time."""
    from gmrules.rules import check_topology

    calls = []
    graph = check_topology.Side.graph
    monkeypatch.setattr(check_topology.Side, "graph",
                        lambda self, alphas=None: calls.append(1) or graph(self, alphas))
    embeddings = "".join(f"embedding k{i} : float on <a0> = 1\n" for i in range(200))
    rule = "rule cut(n0: <a0>) {\n left { n0 -a2- n1:<a0> }\n right { n0 -a2- n0  n1 -a2- n1 }\n}\n"
    diags = check_text("gmap 2\nembedding pos : vec3 on vertex\n" + embeddings + rule)
    assert [d for d in diags if d.severity == "error"] == []
    orbit_types = 2  # vertex, <a0>
    assert 0 < len(calls) <= 4 * orbit_types


def test_a_let_chain_too_deep_to_compile_is_rejected_where_it_passes_the_limit() -> None:
    from gmrules.rules.check_lets import MAX_INLINED_DEPTH

    n = MAX_INLINED_DEPTH + 50
    lets = "".join(f"    let a{i} = a{i - 1} + 1.0\n" for i in range(1, n))
    text = ("gmap 1\nembedding q : float on vertex\nattribute chain(v: vertex) {\n"
            f"    let a0 = v.q\n{lets}    v.q = a{n - 1}\n}}\n")
    diags = check_text(text)
    # a0 = v.q is one operation deep (line 4), so a400 (line 404) is the first past 400
    assert [(d.code, d.line) for d in diags] == [("E-too-deep", 4 + MAX_INLINED_DEPTH)]
