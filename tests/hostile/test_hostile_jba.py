"""Hostile JBA files: each corrupt file is refused with ``gmrules: error:`` naming the file,
the line and the dart, never a traceback."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

SQUARE = (Path(__file__).parent.parent / "data" / "jerboa" / "square.jba").read_text()
LINES = SQUARE.splitlines()
FIRST_DART = LINES.index("0 1 5 0")  # 0-based index of the first dart line


def _edit(line: int, text: str) -> str:
    """The square with its 0-based line ``line`` replaced."""
    out = list(LINES)
    out[line] = text
    return "\n".join(out) + "\n"


CASES = {
    "truncated in the darts": ("\n".join(LINES[:FIRST_DART + 5]) + "\n",
                               rf":{FIRST_DART + 6}: the file ends after 5 of its 12 darts"),
    "truncated in the values": ("\n".join(LINES[:-1]) + "\n",
                                r"ends inside the values of 'mass' \(truncated\)"),
    "alpha out of range": (_edit(FIRST_DART + 4, "4 5 3 99"),
                           rf":{FIRST_DART + 5}: dart 4: a2 points to dart 99, which the "
                           "file does not have"),
    "not an involution": (_edit(FIRST_DART + 4, "4 5 3 6"),
                          rf":{FIRST_DART + 5}: dart 4: a2 is not an involution"),
    "a0a2 broken": (_edit(FIRST_DART + 5, "5 4 0 5").replace("\n6 7 11 5\n", "\n6 7 11 6\n"),
                    rf":{FIRST_DART + 5}: dart 4: a0a2 is not an involution"),
    "short dart line": (_edit(FIRST_DART + 1, "1 0 2"),
                        rf":{FIRST_DART + 2}: a dart line is its id and 3 alphas"),
    "words in a dart line": (_edit(FIRST_DART + 1, "1 zero 2 1"),
                             rf":{FIRST_DART + 2}: a dart line"),
    "duplicate dart": (_edit(FIRST_DART + 1, "0 0 2 1"), r"dart 0 appears twice"),
    "not a JBA file": ("solid cube\n", r":1: not a JBA file"),
    "empty file": ("", r":1: not a JBA file"),
    "dimension 7": (SQUARE.replace("dimension 2", "dimension 7"), r":4: dimension 7"),
    "dimension after the embeddings": (
        SQUARE.replace("dimension 2\n", "").replace("nbebd 2\n", "nbebd 2\ndimension 2\n")
        .replace("<a1, a2> java.lang.Double", "<a1, a3> java.lang.Double"),
        r":7: embedding 'mass': 'a3' is not an alpha of a 2-G-map"),
    "orbit word": (SQUARE.replace("<a1, a2> java", "<a1, b2> java"), r"'b2' is not an alpha"),
    "nbebd disagrees": (SQUARE.replace("nbebd 2", "nbebd 3"), r"'nbebd 3' but 2 'ebdid'"),
    "bad value": (SQUARE.replace("1.0 1.0 0.0", "1.0 nan 0.0"), r"a vec3 value is 3 finite"),
    "value of a missing dart": (SQUARE.replace("9 10 \n0.0 1.0", "9 77 \n0.0 1.0"),
                                r"dart 77 is not in the file"),
    "two values for one vertex": (SQUARE.replace("3 4 7 8 \n1.0 1.0", "3 4 7 \n1.0 1.0")
                                  .replace("9 10 \n0.0 1.0", "9 10 8 \n0.0 1.0"),
                                  r"holds two values"),
    "no position": (SQUARE.replace("ebdid 0 pos", "ebdid 0 temperature")
                    .replace("\npos 4\n", "\ntemperature 4\n"), r"no point embedding"),
    "vertex without a position": (SQUARE.replace("pos 4\n0 5 6 11 \n0.0 0.0 0.0\n", "pos 3\n"),
                                  r"the vertex of dart 0 has no position"),
    "unknown section": (SQUARE + "colour 0\n", r"expected an embedding section"),
    "huge dart count": (SQUARE.replace("\n12 0\n", "\n999999999999 0\n"),
                        r"would need 999,999,999,999 darts"),
    "orbit of a4": (SQUARE.replace("<a1, a2> tests.Point3", "<a1, a4> tests.Point3"),
                    r":6: embedding 'pos': 'a4' is not an alpha of a 2-G-map"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_corrupt_jba_file_is_a_clear_error(case: str, tmp_path: Path,
                                             cli: Callable[..., tuple[int, str, str]]) -> None:
    text, message = CASES[case]
    path = tmp_path / "bad.jba"
    path.write_text(text)
    code, _, err = cli("info", path)
    assert code == 1
    assert err.startswith("gmrules: error: ") and str(path) in err, err
    assert __import__("re").search(message, err), err


def test_binary_garbage_is_refused(tmp_path: Path, cli: Callable[..., tuple[int, str, str]]
                                   ) -> None:
    path = tmp_path / "bad.jba"
    path.write_bytes(b"\xff\xfe\x00garbage")
    code, _, err = cli("convert", path, tmp_path / "out.vtu")
    assert code == 1 and "not UTF-8 text" in err


def test_a_folder_named_jba_is_refused(tmp_path: Path, cli: Callable[..., tuple[int, str, str]]
                                       ) -> None:
    (tmp_path / "dir.jba").mkdir()
    code, _, err = cli("info", tmp_path / "dir.jba")
    assert code == 1 and "not a regular file" in err
