"""Hostile JME files: entity bombs, DTDs, broken XML, other encodings.  Each is refused with
``gmrules: error:`` naming the file (and the line), never a traceback, and no entity is
ever expanded."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

BOMB = b"""<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<jerboamodelereditor><modeler name="&lol9;" dimension="2"/></jerboamodelereditor>
"""

EXTERNAL = b"""<?xml version="1.0"?>
<!DOCTYPE m SYSTEM "file:///etc/passwd">
<jerboamodelereditor><modeler name="x" dimension="2"/></jerboamodelereditor>
"""

CASES = {
    "entity bomb": (BOMB, r":2: a DOCTYPE declaration: gmrules reads no DTD"),
    "external DTD": (EXTERNAL, r":2: a DOCTYPE declaration"),
    "lower-case doctype": (EXTERNAL.replace(b"DOCTYPE", b"doctype"), r"DOCTYPE declaration"),
    "a bare entity": (b'<?xml version="1.0"?>\n<!ENTITY x "y">\n<a/>',
                      r":2: an ENTITY declaration"),
    "UTF-16": ('<?xml version="1.0" encoding="UTF-16"?><!DOCTYPE x><a/>'.encode("utf-16"),
               r"not UTF-8 text"),
    "broken XML": (b"<jerboamodelereditor><modeler dimension='2'>\n<rules>", r"not well-formed"),
    "undefined entity": (b"<jerboamodelereditor>&lol;</jerboamodelereditor>",
                         r":1:\d+: not well-formed XML"),
    "no modeler": (b"<jerboamodelereditor/>", r"no <modeler> element"),
    "empty": (b"", r"not well-formed XML"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_hostile_jme_file_is_a_clear_error(case: str, tmp_path: Path,
                                             cli: Callable[..., tuple[int, str, str]]) -> None:
    data, message = CASES[case]
    path = tmp_path / "bad.jme"
    path.write_bytes(data)
    code, _, err = cli("import-jme", path, "-o", tmp_path / "out")
    assert code == 1
    assert err.startswith("gmrules: error: JME file ") and str(path) in err, err
    assert __import__("re").search(message, err), err
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_folder_or_missing_file(tmp_path: Path, cli: Callable[..., tuple[int, str, str]]
                                  ) -> None:
    (tmp_path / "dir.jme").mkdir()
    for target in (tmp_path / "dir.jme", tmp_path / "missing.jme"):
        code, _, err = cli("import-jme", target, "-o", tmp_path / "out")
        assert code == 1 and "is not a regular file" in err


def test_output_that_is_a_file(tmp_path: Path, cli: Callable[..., tuple[int, str, str]]) -> None:
    src = Path(__file__).parent.parent / "data" / "jerboa" / "broken3d.jme"
    (tmp_path / "out").write_text("x")
    code, _, err = cli("import-jme", src, "-o", tmp_path / "out")
    assert code == 1 and "not a folder" in err


def test_java_with_control_characters_stays_inside_comments(tmp_path: Path) -> None:
    from gmrules.rules.check import check_files, errors_of
    from gmrules.rules.jme import translate_jme

    src = (Path(__file__).parent.parent / "data" / "jerboa" / "broken3d.jme").read_text()
    java = ("return n0.pos;&#13;\n}&#x2028;&#x85;\n"
            "rule evil(n0: &lt;a0&gt;) { left { n0 } right { } }&#9;")
    text = src.replace('<node name="n0" orbit="0,1" kind="SIMPLE"></node>',
                       f'<node name="n0" orbit="0,1" kind="SIMPLE"><expr ebd="pos">{java}'
                       '</expr></node>', 1)
    result = translate_jme(text, "evil.jme")
    rule = result.rules[0].text
    assert "rule evil" in rule and all(
        ln.lstrip().startswith("#") for ln in rule.splitlines() if "evil" in ln)
    (tmp_path / "embeddings.rules").write_text(result.embeddings)
    (tmp_path / "r.rules").write_text(rule)
    assert errors_of(check_files([str(tmp_path / "r.rules")])) == []
