"""A `.rules` file can compute, never execute code: attempts to reach Python are clean
checker errors, and generated kernels never contain user text."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from gmrules.engine.compile.backend_numba import generate, plan_layout, validate_source
from gmrules.rules.compile import lower_attribute
from gmrules.rules.errors import CheckError, RulesSyntaxError
from gmrules.rules.parser import parse
from gmrules.rules.symbols import collect
from gmrules.rules.types import check_attribute

HEADER = "gmap 2\nparam dt = 1\nembedding pos : vec3 on vertex\nembedding m : float on vertex\n"


@pytest.mark.parametrize(("stmt", "code"), [
    ('v.m = __import__("os")', "E-unknown-function"),
    ('v.m = exec("print(1)")', "E-unknown-function"),
    ('v.m = eval("1")', "E-unknown-function"),
    ("v.m = open(1)", "E-unknown-function"),
    ("v.m = getattr(v, 1)", "E-unknown-function"),
    ("v.m = v.__class__", "E-unknown-embedding"),
    ("v.m = v.pos.__dict__", "E-not-a-dart"),
    ("v.m = pos.__dict__", "E-unknown-name"),
    ("v.m = __builtins__", "E-unknown-name"),
    ("v.m = dt.__class__", "E-not-a-dart"),
    ("v.m = norm.__globals__", "E-unknown-name"),
    ("v.__class__ = 1", "E-unknown-embedding"),
    ("v.m = math", "E-unknown-name"),
    ("v.m = np", "E-unknown-name"),
])
def test_python_is_out_of_reach(stmt: str, code: str) -> None:
    s = collect([parse(HEADER + f"attribute r(v: vertex) {{ {stmt} }}")])
    assert s.diagnostics == []
    check_attribute(s.attributes["r"], s)
    assert [d.code for d in s.diagnostics][:1] == [code]
    with pytest.raises(CheckError):
        lower_attribute(s.attributes["r"], s)


@pytest.mark.parametrize("stmt", ['v.m = __import__("os").system("ls")', "v.m = v.__init__(1)"])
def test_method_calls_are_not_grammar(stmt: str) -> None:
    with pytest.raises(RulesSyntaxError):
        parse(HEADER + f"attribute r(v: vertex) {{ {stmt} }}")


def test_user_names_never_reach_generated_code() -> None:
    names = ("os_system", "import_me", "evil_let", "secret_param")
    s = collect([parse(
        "gmap 2\nparam secret_param = 2\nembedding os_system : vec3 on vertex\n"
        "embedding import_me : float on vertex\n"
        "attribute r(v: vertex) { let evil_let = v.import_me * secret_param\n"
        "  v.os_system = v.os_system * evil_let }")])
    src = generate(lower_attribute(s.attributes["r"], s), plan_layout(
        lower_attribute(s.attributes["r"], s)))
    for name in names:
        assert name not in src


@pytest.mark.parametrize("bad", [
    "import os\n",
    "x = __import__('os')\n",
    "t1 = v0[0]\nexec(t1)\n",
    "t1 = evil_name\n",
])
def test_validate_source_rejects_foreign_identifiers(bad: str) -> None:
    with pytest.raises(AssertionError):
        validate_source(bad)


def test_no_eval_or_exec_in_the_language_modules() -> None:
    root = Path(__file__).resolve().parents[1]
    files = ["rules/types.py", "rules/compile.py", "rules/builtins.py", "rules/ir.py",
             "engine/compile/kernels.py", "engine/compile/backend_numpy.py",
             "engine/compile/backend_numba.py"]
    for f in files:
        text = (root / f).read_text()
        for word in _EXEC_WORDS:
            assert re.search(word, text) is None, (f, word)


_EXEC_WORDS = (r"(?<![.\w])eval\(", r"(?<![.\w])exec\(", r"(?<![.\w])compile\(",
               r"__import__\(")


def test_only_validated_generated_code_is_executed() -> None:
    """One module executes Python text, and only after validate_source in that function."""
    root = Path(__file__).resolve().parents[1]
    runners = []
    for f in sorted((root / "engine").rglob("*.py")) + sorted((root / "rules").rglob("*.py")):
        text = f.read_text()
        if any(re.search(word, text) for word in _EXEC_WORDS):
            runners.append(f.relative_to(root).as_posix())
    assert runners == ["engine/compile/generated.py"]
    text = (root / runners[0]).read_text()
    body = text[text.index("def execute("):]
    assert body.index("validate_source(src)") < body.index("compile(src") < body.index("exec(")
