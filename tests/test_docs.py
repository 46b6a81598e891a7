"""The documentation site: the generated reference pages, the nav, the tutorial's files.

The reference pages (`docs/gen_reference.py`) must name every built-in, keyword, grammar
rule, std file and declaration, and every sub-command and option of the command line, so
that a name added to the code and missing from the docs fails here. The tutorial's files are
checked and its tests run, so the code the tutorial shows works. The mkdocs build itself
(`--strict`: broken links and anchors, pages missing from the nav) runs when mkdocs is
installed (`pip install -e '.[docs]'`; CI builds it in any case).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from gmrules.engine.cli.main import build_parser, main
from gmrules.rules.builtins import BUILTINS, CONSTANTS, REDUCTIONS
from gmrules.rules.check_scene import GENERATORS, INTEGRATOR_OPTIONS, INTEGRATORS
from gmrules.rules.parser import KEYWORDS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIAL = DOCS / "tutorial"
STD = sorted((ROOT / "rules" / "std").glob("*.rules"))


def _load(path: Path, name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def gen() -> ModuleType:
    return _load(DOCS / "gen_reference.py", "gen_reference")


@pytest.fixture(scope="module")
def pages(gen: ModuleType) -> dict[str, str]:
    return gen.pages()


def test_language_page_names_every_builtin_keyword_integrator_and_grammar_rule(pages):
    page = pages["reference/language.md"]
    for name in [*BUILTINS, *REDUCTIONS, *CONSTANTS, *KEYWORDS]:
        assert f"`{name}`" in page, name
    for name, b in BUILTINS.items():  # every signature, and the doc line
        for args, result in b.sigs:
            assert f"`{name}({', '.join(args)}) -> {result}`" in page
        assert b.doc.replace("|", "\\|") in page
    for name in INTEGRATORS:
        assert f"| `{name}` |" in page, name
    for name, options in INTEGRATOR_OPTIONS.items():
        for key in options:
            assert f"`{key}`" in page, (name, key)
    for gen in GENERATORS.values():
        assert f"`{gen.signature()}`" in page, gen.name
    grammar = (ROOT / "rules" / "grammar.lark").read_text(encoding="utf-8")
    rules = re.findall(r"^[?!]?([a-z_]+)(?:\.\d+)?:", grammar, flags=re.M)
    assert len(rules) > 40
    for rule in rules:
        assert re.search(rf"^[?!]?{rule}(\.\d+)?:", page, flags=re.M), rule


def test_std_page_has_every_file_and_declaration(pages):
    page = pages["reference/std.md"]
    for path in STD:
        assert f"## std/{path.stem} {{#std-{path.stem}}}" in page, path.name
        assert f"(#std-{path.stem})" in page  # in the table of files
        for decl in re.findall(r"^(?:rule|attribute) +[A-Za-z_0-9]+", path.read_text(), re.M):
            assert decl in page, (path.name, decl)


def test_std_page_shows_the_comment_above_a_declaration(pages):
    page = pages["reference/std.md"]
    section = page.split("## std/mass2d ")[1].split("\n## ")[0]
    comment, decl = section.index("The face of corner c"), section.index("attribute corner_mass")
    assert comment < decl
    assert "(\\<a1\\>, a corner of a face)" in section  # an orbit in prose is not an HTML tag


def test_escape_leaves_code_spans(gen):
    assert gen._escape("a <a1> x_y `<a0> x_y`") == "a \\<a1\\> x\\_y `<a0> x_y`"


def test_cli_page_has_every_subcommand_and_option(pages):
    page = pages["reference/cli.md"]
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert len(subs.choices) >= 10
    for name, sub in subs.choices.items():
        assert f"## gmrules {name}\n" in page, name
        for action in sub._actions:
            for option in action.option_strings:
                assert option in page, (name, option)


def test_cli_page_does_not_depend_on_the_terminal(gen, monkeypatch):
    monkeypatch.setenv("COLUMNS", "40")
    narrow = gen.cli_page()
    monkeypatch.setenv("COLUMNS", "250")
    assert gen.cli_page() == narrow


def test_every_page_is_in_the_nav_and_every_nav_page_exists(pages):
    nav = re.findall(r"^\s+- (?:[^:\n]+: )?(\S+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(),
                     flags=re.M)
    written = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")
               if "reference" not in p.relative_to(DOCS).parts}
    assert written | set(pages) == set(nav)


def test_tutorial_files_check_and_its_tests_pass(tmp_path, monkeypatch):
    rules = sorted(TUTORIAL.glob("*.rules"))
    assert main(["check", *map(str, rules)]) == 0
    shown = (DOCS / "tutorial.md").read_text(encoding="utf-8")
    for path in [*rules, *TUTORIAL.glob("test_*.py")]:
        assert f'--8<-- "tutorial/{path.name}"' in shown, path.name
    work = tmp_path / "tutorial"  # a copy, as the tutorial says: nothing is written in docs/
    shutil.copytree(TUTORIAL, work, ignore=shutil.ignore_patterns("out", "__pycache__"))
    monkeypatch.chdir(work)
    for test in sorted(work.glob("test_*.py")):
        module = _load(test, f"tutorial_{test.stem}")
        funcs = [f for n, f in vars(module).items() if n.startswith("test_") and callable(f)]
        assert funcs, test.name
        for f in funcs:
            f()


def test_tutorial_test_can_fail(tmp_path, monkeypatch):
    # the drag test compares with the formula: a scene without the drag must fail it
    work = tmp_path / "tutorial"
    shutil.copytree(TUTORIAL, work, ignore=shutil.ignore_patterns("out", "__pycache__"))
    falling = work / "falling.rules"
    falling.write_text(falling.read_text().replace("        air_drag\n", ""))
    module = _load(work / "test_drag.py", "tutorial_drag_broken")
    with pytest.raises(AssertionError):
        module.test_air_drag_matches_the_discrete_solution()


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "site" / "reference" / "std" / "index.html").is_file()
    tutorial = (tmp_path / "site" / "tutorial" / "index.html").read_text(encoding="utf-8")
    assert "--8&lt;--" not in tutorial and "air_drag" in tutorial  # the snippets were included
