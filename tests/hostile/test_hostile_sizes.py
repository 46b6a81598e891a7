"""Meshes and rewrite rounds of any size: refused before allocating when they would not fit
(the G-map's int32 limit, the available memory, ``--max-memory``), with the estimate in the
message; the estimates stay within a stated factor of the measured footprint."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import MemoryBudgetError
from gmrules.engine.gmap import budget as budget_mod
from gmrules.engine.gmap.budget import (
    ESTIMATE_FACTOR,
    MemoryBudget,
    mesh_bytes_per_dart,
    parse_size,
    round_bytes,
)
from gmrules.engine.mesh import from_spec, load_mesh
from gmrules.engine.mesh.generators import polyline
from gmrules.engine.rewrite.apply import apply_rule, load_rules

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: a refused mesh allocates less than this (nothing proportional to its size)
NOTHING = 1 << 20
#: the rewrite round's estimate covers the std rule with the largest temporaries
#: (split_edge); for others it is up to this factor above the measured peak
ROUND_FACTOR = 2.5


def _peak(fn, *args, **kwargs) -> tuple[object, int]:
    """(result or raised exception, tracemalloc peak in bytes) of a call."""
    tracemalloc.start()
    try:
        out = fn(*args, **kwargs)
    except Exception as exc:  # the refusals under test
        out = exc
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, peak


@pytest.fixture
def one_gib(monkeypatch) -> None:
    """Pretend the machine has 1 GiB available, whatever it has."""
    monkeypatch.setattr(budget_mod, "available_memory", lambda: (1 << 30, "MemAvailable"))


# ------------------------------------------------------------------ refusals


@pytest.mark.parametrize("spec, darts", [("grid:100000x100000", 80_000_000_000),
                                         ("box:1000x1000x1000:tet", 144_000_000_000),
                                         ("line:10000000000", 20_000_000_000)])
def test_specs_beyond_int32_darts_are_refused_before_allocating(spec: str, darts: int) -> None:
    err, peak = _peak(load_mesh, spec)
    assert isinstance(err, MemoryBudgetError), err
    assert err.darts == darts and f"{darts:,} darts" in str(err) and "int32" in str(err)
    assert peak < NOTHING


def test_a_mesh_over_the_available_memory_is_refused(one_gib) -> None:
    """polyline(10^9): 2·10^9 darts fit int32 but not 1 GiB."""
    err, peak = _peak(polyline, 1_000_000_000)
    assert isinstance(err, MemoryBudgetError), err
    assert err.budget == 1 << 30 and err.needed == 2_000_000_000 * mesh_bytes_per_dart(1)
    assert "available memory (MemAvailable)" in str(err) and "GiB" in str(err)
    assert peak < NOTHING


def test_max_memory_replaces_the_available_memory(one_gib) -> None:
    small = MemoryBudget(parse_size("1M"))
    with pytest.raises(MemoryBudgetError, match=r"more than the 1\.0 MiB of --max-memory"):
        from_spec("grid:100x100", small)
    g = from_spec("grid:100x100", MemoryBudget(parse_size("2G")))  # above the 1 GiB
    assert g.memory_budget.max_bytes == 2 << 30


def test_cli_info_refuses_with_the_estimate(capsys) -> None:
    assert main(["info", "grid:1000x1000", "--max-memory", "10M"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("gmrules: error: grid(1000, 1000) would need 8,000,000 darts, about")
    assert "Traceback" not in err


def test_cli_run_refuses_a_huge_polyline(tmp_path: Path, capsys) -> None:
    text = (EXAMPLES / "rope.rules").read_text()
    assert "mesh polyline(20, length=1)" in text
    scene = tmp_path / "rope.rules"
    scene.write_text(text.replace("polyline(20, length=1)", "polyline(1000000000, length=1)"))
    assert main(["run", str(scene), "--steps", "1", "--max-memory", "2G"]) == 1
    err = capsys.readouterr().err
    assert "gmrules: error: polyline(1000000000) would need 2,000,000,000 darts" in err
    assert "2.0 GiB of --max-memory" in err


@pytest.mark.parametrize("text", ["0", "abc", "-1G", "1x", ""])
def test_bad_max_memory_is_a_usage_error(text: str, capsys) -> None:
    assert main(["info", "grid:2x2", "--max-memory", text]) == 2
    assert "--max-memory" in capsys.readouterr().err


def test_parse_size() -> None:
    assert parse_size("2G") == 2 << 30 and parse_size("512M") == 512 << 20
    assert parse_size("1.5GB") == 3 << 29 and parse_size("100000") == 100000
    assert parse_size("64KiB") == 64 << 10


def test_meminfo_is_read(tmp_path: Path) -> None:
    info = tmp_path / "meminfo"
    info.write_text("MemTotal:  8000 kB\nMemFree:  100 kB\nMemAvailable:    2048 kB\n")
    assert budget_mod._meminfo(info) == 2048 * 1024
    assert budget_mod._meminfo(tmp_path / "missing") is None

    got, source = budget_mod.available_memory()
    if Path("/proc/meminfo").exists():  # Linux: MemAvailable, or a lower cgroup limit
        assert source in ("MemAvailable", "cgroup") and got is not None and got > 0


# ------------------------------------------------------------------ rewrite rounds


def test_a_round_that_would_not_fit_is_refused_and_changes_nothing() -> None:
    symbols = load_rules("std/topology2d")
    g = from_spec("grid:20x20:tri")
    before = g.copy()
    with pytest.raises(MemoryBudgetError, match=r"applying triangle_1to3 \(800 matches, "
                                                r"\+9,600 darts\) would need 14,400 darts"):
        apply_rule(g, "triangle_1to3", symbols, budget=MemoryBudget(parse_size("1M")))
    np.testing.assert_array_equal(g.alphas, before.alphas)
    assert g.size == before.size
    g.memory_budget = MemoryBudget(parse_size("1M"))  # the G-map's own budget, by default
    with pytest.raises(MemoryBudgetError):
        apply_rule(g, "triangle_1to3", symbols)


def test_cli_apply_stops_cleanly_at_the_round_that_would_not_fit(tmp_path: Path,
                                                                 capsys) -> None:
    """Each round of triangle_1to3 triples the darts: 12 · 3^k after round k.  With 5 MiB,
    rounds 1-7 fit and round 8 (78,732 darts) would not; the output holds round 7's mesh."""
    out = tmp_path / "out.vtu"
    code = main(["apply", "std/topology2d", "triangle_1to3", "grid:1x1:tri", "-n", "40",
                 "-o", str(out), "--max-memory", "5M"])
    captured = capsys.readouterr()
    assert code == 1
    assert "round 7: triangle_1to3" in captured.out and "round 8:" not in captured.out
    assert ("gmrules: error: round 8 of 40 not started: applying triangle_1to3 (4,374 matches, "
            "+52,488 darts) would need 78,732 darts") in captured.err
    assert f"{out} holds the mesh after round 7" in captured.err
    assert load_mesh(out).count_cells("face") == 2 * 3**7


# ------------------------------------------------------------------ the estimates


def _index_bytes(g) -> int:
    """Bytes of the cell indexes (allocated by numba, which tracemalloc does not see)."""
    return sum(i.labels.nbytes + i.reps.nbytes for i in g._indexes.values())


@pytest.mark.parametrize("spec", ["grid:100x100:tri", "grid:100x100", "box:8x8x8:tet",
                                  "line:20000"])
def test_mesh_estimate_is_within_the_stated_factor(spec: str) -> None:
    from_spec(spec.replace("100x100", "2x2").replace("8x8x8", "1x1x1").replace("20000", "2"))

    def build_and_index():
        g = from_spec(spec)
        g.n_cells(), g.n_components()  # every cell index, as gmrules info builds them
        return g

    g, peak = _peak(build_and_index)
    measured = peak + _index_bytes(g)
    estimate = g.n_darts * mesh_bytes_per_dart(g.dim)
    assert measured <= estimate <= ESTIMATE_FACTOR * measured, (estimate, measured)


@pytest.mark.parametrize("spec, rules, rule", [
    ("grid:60x60:tri", "std/topology2d", "split_edge"),
    ("grid:60x60:tri", "std/topology2d", "triangle_1to3"),
    ("box:5x5x5:tet", "std/topology3d", "tet_1to4")])
def test_round_estimate_is_within_the_stated_factor(spec: str, rules: str, rule: str) -> None:
    symbols = load_rules(rules)
    apply_rule(from_spec(spec.replace("60x60", "2x2").replace("5x5x5", "1x1x1")), rule,
               symbols)
    g = from_spec(spec)
    g.n_cells()
    report, peak = _peak(apply_rule, g, rule, symbols)
    measured = peak + _index_bytes(g)
    estimate = round_bytes(g.size, len(g._indexes))
    assert report.created > 0
    assert measured <= estimate <= ROUND_FACTOR * measured, (estimate, measured)


GROW = """gmap 2
use "std/topology2d"

scene grow {
    mesh grid(2, 2, size=(1, 1), tri="alternate")
    step {
        apply triangle_1to3
    }
    run 9 steps
}
"""


@pytest.mark.parametrize("resumed", [False, True], ids=["fresh", "resumed"])
def test_cli_run_refuses_a_step_whose_rewrite_would_not_fit(tmp_path: Path, capsys,
                                                            resumed: bool) -> None:
    """Every step triples the darts (96 · 3^k); with 5 MiB, step 6 (104,976 darts) is
    refused, in a fresh run and in one resumed from a checkpoint of step 2 (whose G-map
    comes from the checkpoint, not from the scene's mesh)."""
    scene = tmp_path / "grow.rules"
    scene.write_text(GROW)
    args = ["run", str(scene), "--max-memory", "5M"]
    if resumed:
        ckpt = tmp_path / "c.npz"
        assert main(["run", str(scene), "--steps", "2", "--checkpoint", str(ckpt)]) == 0
        args += ["--resume", str(ckpt)]
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err
    assert ("gmrules: error: applying triangle_1to3 (5,832 matches, +69,984 darts) would "
            "need 104,976 darts") in err and "5.0 MiB of --max-memory" in err
