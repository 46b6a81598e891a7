"""A study's table: one row per point, written as CSV and JSON.

Columns are the union of the rows' keys, in the order they first appear; a missing value is
empty in the CSV and null in the JSON.  Non-finite floats become null in the JSON (strict
JSON has no NaN) and ``nan``/``inf`` in the CSV.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["columns", "read_json", "write_tables"]


def columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Every key of ``rows``, in first-seen order."""
    return list(dict.fromkeys(k for r in rows for k in r))


def _finite(x: Any) -> Any:
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_tables(rows: Sequence[dict[str, Any]], stem: str | os.PathLike,
                 extra: dict[str, Any] | None = None) -> list[str]:
    """Write ``STEM.csv`` and ``STEM.json`` (``{"rows": [...], **extra}``); returns the
    paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    cols = columns(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: "" if r.get(k) is None else r.get(k) for k in cols})
    csv_path, json_path = stem.with_suffix(".csv"), stem.with_suffix(".json")
    _atomic(csv_path, buf.getvalue())
    doc = {**(extra or {}), "rows": [{k: _finite(r.get(k)) for k in cols} for r in rows]}
    _atomic(json_path, json.dumps(doc, indent=1, default=_finite) + "\n")
    return [str(csv_path), str(json_path)]


def read_json(path: str | os.PathLike) -> dict[str, Any]:
    """A table written by :func:`write_tables`."""
    return json.loads(Path(path).read_text())
