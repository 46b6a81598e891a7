"""``gmrules sweep``: a scene over the Cartesian product of parameter values.

Each point runs in its own folder ``OUT/NNNN-name=value-.../`` (the scene's outputs go
there) and saves ``point.json`` (its settings, row and ``--json`` report) when done; the
sweep gathers every row into ``OUT/sweep.csv`` and ``OUT/sweep.json``.  With ``resume``, a
point whose folder holds a ``point.json`` of the same settings is not run again.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gmrules.engine.study.axes import product
from gmrules.engine.study.point import Point, PointResult
from gmrules.engine.study.pool import Executor, run_points
from gmrules.engine.study.table import write_tables

__all__ = ["SweepResult", "point_folder", "run_sweep", "sweep_points"]

POINT_FILE = "point.json"


@dataclass
class SweepResult:
    """A finished sweep.

    Attributes:
        rows: one row per point, in the points' order.
        files: the tables written.
        skipped: points found done (``resume``) and not run again.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    skipped: int = 0


def _label(value: float) -> str:
    return f"{value:g}"


def point_folder(out: Path, index: int, params: dict[str, float]) -> Path:
    """``OUT/NNNN-k=100-damping=0.01`` (characters outside ``[A-Za-z0-9._=+-]`` become
    ``_``)."""
    name = "-".join([f"{index:04d}", *(f"{k}={_label(v)}" for k, v in params.items())])
    return out / re.sub(r"[^A-Za-z0-9._=+-]", "_", name)


def sweep_points(scene_file: str, scene: str | None, axes: dict[str, list[float]],
                 out: Path, base: Point | None = None) -> list[Point]:
    """The points of the product of ``axes``, each writing under its own folder; ``base``
    gives the other settings (integrator, dt, steps, threads, backend)."""
    base = base or Point(0, scene_file, scene)
    points = []
    for k, params in enumerate(product(axes)):
        dt = params.pop("dt", base.dt)
        points.append(Point(k, scene_file, scene, {**base.params, **params},
                            base.integrator, dt, base.steps,
                            str(point_folder(out, k, {**params, **({"dt": dt} if "dt" in
                                                                     axes else {})})),
                            base.samples, base.threads, base.thread_cap, base.backend,
                            {**base.tags}))
    return points


def _done(point: Point) -> dict[str, Any] | None:
    """The saved row of ``point`` when its folder holds one of the same settings."""
    assert point.out_dir is not None
    path = Path(point.out_dir) / POINT_FILE
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or not isinstance(saved.get("point"), dict) or \
            _settings(saved["point"]) != _settings(json.loads(json.dumps(asdict(point)))):
        return None
    row = saved.get("row")
    return row if isinstance(row, dict) else None


def _settings(point: dict[str, Any]) -> dict[str, Any]:
    """What makes a point the same point (the executor's thread cap does not)."""
    return {k: v for k, v in point.items() if k != "thread_cap"}


def _save(result: PointResult) -> None:
    folder = Path(result.point.out_dir or ".")
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{POINT_FILE}.tmp{os.getpid()}"
    tmp.write_text(json.dumps(result.as_json(), default=lambda x: None) + "\n")
    os.replace(tmp, folder / POINT_FILE)


def run_sweep(points: Sequence[Point], out: Path, executor: Executor | None = None,
              resume: bool = False,
              progress: Callable[[int, int, dict[str, Any]], None] | None = None,
              name: str = "sweep") -> SweepResult:
    """Run ``points`` (skipping those done, with ``resume``), save each point's
    ``point.json`` as it finishes, and write ``OUT/NAME.csv`` and ``OUT/NAME.json``.

    Args:
        progress: ``progress(done, total, row)`` as each point finishes.
    """
    rows: dict[int, dict[str, Any]] = {}
    todo = []
    for p in points:
        row = _done(p) if resume else None
        if row is None:
            todo.append(p)
        else:
            rows[p.index] = row
    result = SweepResult(skipped=len(rows))
    total = len(points)
    for res in run_points(todo, executor):
        _save(res)
        rows[res.point.index] = res.row()
        if progress is not None:
            progress(len(rows), total, rows[res.point.index])
    result.rows = [rows[p.index] for p in points]
    result.files = write_tables(result.rows, out / name)
    return result
