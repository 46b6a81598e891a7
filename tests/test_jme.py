"""Jerboa editor files (.jme) imported as `.rules` files: each construct of the hand-written
modelers in tests/data/jerboa, the checker's verdicts on the result, and a translated rule
applied to a JBA mesh."""

from __future__ import annotations

from pathlib import Path

import pytest
from gmrules.engine.cli import main
from gmrules.engine.mesh import read_jba
from gmrules.rules.check import check_files, errors_of
from gmrules.rules.jme import JmeError, read_jme, translate_jme

DATA = Path(__file__).parent / "data" / "jerboa"


@pytest.fixture(scope="module")
def surface():
    return read_jme(DATA / "surface2d.jme")


def _rule(result, name: str) -> str:
    return next(r.text for r in result.rules if r.name == name)


def _body(text: str) -> list[str]:
    """The rule's lines, stripped, without comments and blank lines."""
    return [ln.strip() for ln in text.splitlines() if ln.strip() and not
            ln.strip().startswith("#")]


def test_modeler_dimension_and_embeddings(surface) -> None:
    assert surface.modeler == "Surface2D" and surface.dim == 2
    assert [r.name for r in surface.rules] == ["UnsewFaces", "SplitEdge", "Triangulate",
                                               "Remove_Face", "SewFaces"]
    lines = _body(surface.embeddings)
    assert lines == ['use "std/base"', "embedding mass : float on <a1,a2>"]
    assert any("'colour' (java.awt.Color) is not declared" in n for n in surface.notes)


def test_face_unsew_hook_labels_and_loops(surface) -> None:
    assert _body(_rule(surface, "UnsewFaces")) == [
        "gmap 2", 'use "embeddings"', "rule UnsewFaces(n0: <a0>) {",
        "left {", "n0 n1:<a0>", "n0 -a2- n1", "}",
        "right {", "n0:<a0> n1:<a0>", "n0 -a2- n0", "n1 -a2- n1", "}", "}"]


def test_edge_split_java_expressions_become_commented_defaults(surface) -> None:
    text = _rule(surface, "SplitEdge")
    assert "n0:<a2> m0:<a2> m1:<a2> n1:<a2>" in text
    assert "m0 -a1- m1" in text
    assert "    #     return Vec3.middle(n0.pos, n1.pos);" in text
    assert "    # m0.pos = vec3(0, 0, 0)" in text and "    # m0.mass = 0.0" in text
    assert [(j.rule, j.what) for j in surface.java if j.rule == "SplitEdge"] == [
        ("SplitEdge", "m0.pos"), ("SplitEdge", "m0.mass")]


def test_orbit_labels_with_minus_one_explicit_arcs_and_a_precondition(surface) -> None:
    text = _rule(surface, "Triangulate")
    assert "n0:<a0,_> m0:<_,a2> m1:<a1,a2>" in text
    assert "n0 -a1- m0" in text and "m0 -a0- m1" in text
    assert "#     return n0.mass > 0 && true;" in text  # XML entities decoded, commented
    assert "#     for (JerboaDart d : gmap.collect(n0" in text  # multi-line Java kept
    assert "colour is not declared" in text
    assert ("Triangulate", "precondition") in [(j.rule, j.what) for j in surface.java]


def test_hooks_follow_paramstopo_and_merges_keep_the_old_value(surface) -> None:
    text = _rule(surface, "SewFaces")
    assert "rule SewFaces(n1: <a0>, n0: <a0>) {" in text
    assert "    n0.pos = n0.pos" in text and "    n0.mass = n0.mass" in text


def test_names_are_made_valid_and_hookless_rules_skipped(surface) -> None:
    assert "rule Remove_Face(j_left: <a0,a1>) {" in _rule(surface, "Remove_Face")
    assert "right { }" in _rule(surface, "Remove_Face")
    assert [r for r, _ in surface.skipped] == ["CreateDart"]
    assert "rule 'Remove-Face': node 'left' is named 'j_left'" in surface.notes


def test_cli_writes_files_that_pass_check(tmp_path: Path, capsys) -> None:
    out = tmp_path / "imported"
    code = main(["import-jme", str(DATA / "surface2d.jme"), "-o", str(out)])
    _, err = capsys.readouterr()
    assert code == 0
    assert "gmrules: warning:" in err and "SplitEdge: m0.pos" in err
    assert "rule 'CreateDart' not translated" in err
    files = sorted(p.name for p in out.iterdir())
    assert files == ["Remove_Face.rules", "SewFaces.rules", "SplitEdge.rules",
                     "Triangulate.rules", "UnsewFaces.rules", "embeddings.rules"]
    diagnostics = check_files([str(p) for p in sorted(out.iterdir())])
    assert errors_of(diagnostics) == []
    # importing again replaces the files gmrules wrote
    assert main(["import-jme", str(DATA / "surface2d.jme"), "-o", str(out)]) == 0


def test_check_gives_the_topological_verdict(tmp_path: Path, capsys) -> None:
    out = tmp_path / "broken"
    assert main(["import-jme", str(DATA / "broken3d.jme"), "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["check", str(out / "UnsewVolumes.rules")]) == 0
    assert main(["check", str(out / "HalfUnsew.rules")]) == 1
    got, _ = capsys.readouterr()
    assert "preserved node 'n1' loses a3" in got
    # two single-dart hooks (empty orbits) sewn along a3 alone: the cycle condition fails
    assert "rule SewDarts(d0: <>, d1: <>) {" in (out / "SewDarts.rules").read_text()
    assert main(["check", str(out / "SewDarts.rules")]) == 1
    got, _ = capsys.readouterr()
    assert "a0a3a0a3 is not a cycle at 'd0'" in got


def test_a_translated_rule_applies_to_a_jba_mesh(tmp_path: Path, capsys) -> None:
    out = tmp_path / "imported"
    assert main(["import-jme", str(DATA / "surface2d.jme"), "-o", str(out)]) == 0
    result = tmp_path / "torn.jba"
    code = main(["apply", str(out / "UnsewFaces.rules"), "UnsewFaces",
                 str(DATA / "square.jba"), "-o", str(result)])
    assert code == 0, capsys.readouterr()
    g = read_jba(result)
    assert g.n_cells() == {0: 6, 1: 6, 2: 2}  # the diagonal torn: 2 free triangles
    assert g.free_darts()[2] == g.n_darts


def test_a_foreign_file_in_the_folder_is_not_replaced(tmp_path: Path, capsys) -> None:
    (tmp_path / "embeddings.rules").write_text("# mine\n")
    assert main(["import-jme", str(DATA / "surface2d.jme"), "-o", str(tmp_path)]) == 1
    assert "not a file gmrules wrote" in capsys.readouterr().err
    assert (tmp_path / "embeddings.rules").read_text() == "# mine\n"


def test_a_3d_modeler_uses_its_dimension() -> None:
    result = read_jme(DATA / "broken3d.jme")
    assert result.dim == 3 and result.notes == []
    assert "rule UnsewVolumes(n0: <a0,a1>) {" in _rule(result, "UnsewVolumes")


def test_malformed_rules_are_errors_naming_the_rule() -> None:
    text = (DATA / "broken3d.jme").read_text()
    with pytest.raises(JmeError, match=r"rule 'HalfUnsew': an arcloop names node 'n9'"):
        translate_jme(text.replace('arcloop dim="3" node="n0"></arcloop></arcs>',
                                   'arcloop dim="3" node="n9"></arcloop></arcs>'), "b.jme")
    with pytest.raises(JmeError, match=r"orbit '0,x' holds 'x'"):
        translate_jme(text.replace('orbit="0,1" kind="HOOK"', 'orbit="0,x" kind="HOOK"', 1))
    with pytest.raises(JmeError, match=r"dimension '5'"):
        translate_jme(text.replace('dimension="3"', 'dimension="5"'))


_SMALL = """<?xml version="1.0"?>
<jerboamodelereditor><modeler name="m" dimension="2">
  <embeddings>
    <embedding name="point" type="x.Point3" orbit="1,2"/>
    <embedding name="k" type="java.lang.Float" orbit="0"/>
    <embedding name="k!" type="java.lang.Integer" orbit="0,1"/>
  </embeddings>
  <rules>{rules}</rules>
</modeler></jerboamodelereditor>"""

_UNSEW = """<rule name="{name}"><left><nodes>
  <node name="n0" orbit="0" kind="HOOK"/><node name="n1" orbit="0" kind="SIMPLE"/></nodes>
  <arcs><arc dim="2" a="n0" b="n1"/></arcs></left>
  <right><nodes><node name="n0" orbit="0"><expr ebd="point">return n0.point;</expr></node>
  <node name="n1" orbit="0"/></nodes>
  <arcs><arcloop dim="2" node="n0"/><arcloop dim="2" node="n1"/></arcs></right></rule>"""


def test_point_is_pos_and_names_never_leave_their_folder(tmp_path: Path, capsys) -> None:
    rules = "".join(_UNSEW.format(name=n) for n in ("embeddings", "../../evil", "a b"))
    result = translate_jme(_SMALL.format(rules=rules), "m.jme")
    assert _body(result.embeddings) == ['use "std/base"', "embedding k : float on <a0>",
                                        "embedding k_ : int on <a0,a1>"]
    assert "embedding 'point' (x.Point3 on <a1,a2>) is std/base's pos" in result.notes[0]
    assert [r.name for r in result.rules] == ["embeddings_2", "______evil", "a_b"]
    assert "    n0.pos = n0.pos" in result.rules[0].text
    src = tmp_path / "m.jme"
    src.write_text(_SMALL.format(rules=rules))
    out = tmp_path / "out"
    assert main(["import-jme", str(src), "-o", str(out)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [
        "______evil.rules", "a_b.rules", "embeddings.rules", "embeddings_2.rules"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.jme", "out"]
    assert errors_of(check_files([str(p) for p in out.iterdir()])) == []
