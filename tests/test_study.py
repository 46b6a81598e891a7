"""The study room: grids, sweeps (serial, process pool, Dask), benches, references, metrics."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import StudyError
from gmrules.engine.study.axes import integrators_of, parse_axes, parse_values, product
from gmrules.engine.study.bench import BenchSpec, run_bench
from gmrules.engine.study.metrics import errors, pareto, pick
from gmrules.engine.study.point import Point, run_point
from gmrules.engine.study.pool import Executor
from gmrules.engine.study.reference import match_vertices, steps_for
from gmrules.engine.study.sweep import run_sweep, sweep_points

ROOT = Path(__file__).resolve().parents[1]
ROPE = str(ROOT / "examples" / "rope.rules")

# one free vertex on a spring along x: x'' = -(k/m)(x - l0), x(0) = 1.1, v(0) = 0
OSC = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m

attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}

scene osc {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {
        force = vec3(0, 0, 0)
        spring
        integrate symplectic_euler
    }
    run 100 steps every 10 -> "out/osc.pvd" write pos, vel
}
"""


@pytest.fixture
def osc(tmp_path: Path) -> str:
    path = tmp_path / "osc.rules"
    path.write_text(OSC)
    return str(path)


# ----------------------------------------------------------------------------- grids


def test_values_lists_and_log_ranges() -> None:
    assert parse_values("1,2.5,3", "x") == [1.0, 2.5, 3.0]
    assert parse_values("1e-4:1e-2:3", "x") == pytest.approx([1e-4, 1e-3, 1e-2])
    assert parse_values("2:2:1", "x") == [2.0]
    assert parse_axes(["k=1,2", "n=10"]) == {"k": [1.0, 2.0], "n": [10.0]}
    assert product({"a": [1.0, 2.0], "b": [3.0, 4.0]}) == [
        {"a": 1.0, "b": 3.0}, {"a": 1.0, "b": 4.0}, {"a": 2.0, "b": 3.0}, {"a": 2.0, "b": 4.0}]


@pytest.mark.parametrize("text", ["1:0.1:3", "0:1:3", "1e-4:1e-2", "1e-4:1e-2:0", "a,b",
                                  "1e-4:1e-2:x", "nan"])
def test_bad_ranges_are_study_errors(text: str) -> None:
    with pytest.raises(StudyError):
        parse_values(text, "--dt", positive=True)


def test_integrators_are_checked_against_the_registry() -> None:
    assert integrators_of("rk4,verlet,rk4") == ["rk4", "verlet"]
    with pytest.raises(StudyError, match="unknown integrator 'rk5'"):
        integrators_of("rk4,rk5")


def test_steps_are_a_multiple_of_the_frames_and_reach_t_end() -> None:
    steps = steps_for(0.1, 3e-3, 10)
    assert steps % 10 == 0 and 0.1 / steps <= 3e-3 < 0.1 / (steps - 10)


# ------------------------------------------------------------------- references, metrics


def test_vertices_match_by_initial_place_on_nested_meshes() -> None:
    coarse = np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0]])
    fine = np.array([[0.0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [0.75, 0, 0], [1.0, 0, 0]])
    assert match_vertices(coarse, coarse).tolist() == [0, 1, 2]
    assert match_vertices(coarse, fine).tolist() == [0, 2, 4]
    with pytest.raises(StudyError, match="no vertex at the initial place"):
        match_vertices(fine, coarse)


def test_errors_follow_their_formulas() -> None:
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(4, 3, 3))
    pos = ref + rng.normal(scale=1e-3, size=ref.shape)
    vel, ref_vel = rng.normal(size=ref.shape), rng.normal(size=ref.shape)
    mass = np.array([0.0, 1.0, 2.0])
    got = errors(pos, vel, mass, ref, ref_vel, mass, np.arange(3))
    d = np.sqrt(((pos - ref) ** 2).sum(axis=2))
    assert got["final_max"] == pytest.approx(d[-1].max())
    assert got["frames_rms"] == pytest.approx(math.sqrt((d ** 2).mean()))
    k = [0.5 * sum(mass[i] * vel[f, i] @ vel[f, i] for i in range(3)) for f in range(4)]
    kr = [0.5 * sum(mass[i] * ref_vel[f, i] @ ref_vel[f, i] for i in range(3))
          for f in range(4)]
    assert got["energy_error"] == pytest.approx(
        max(abs(a - b) for a, b in zip(k, kr, strict=True)) / max(kr))


def test_pareto_front_and_pick() -> None:
    rows = [{"status": "ok", "c": 1.0, "e": 1e-2}, {"status": "ok", "c": 2.0, "e": 1e-2},
            {"status": "ok", "c": 3.0, "e": 1e-4}, {"status": "diverged", "c": 0.5, "e": None},
            {"status": "ok", "c": 4.0, "e": 1e-3}]
    assert [r["c"] for r in pareto(rows, "c", "e")] == [1.0, 3.0]
    assert pick(rows, 1e-3, "c", "e")["c"] == 3.0
    assert pick(rows, 1e-6, "c", "e") is None


# ----------------------------------------------------------------------------- points


def test_a_diverging_point_is_a_row_with_its_step(osc: str) -> None:
    res = run_point(Point(0, osc, dt=0.5, steps=50))  # ω dt = 5 > 2: unstable
    assert res.status == "diverged" and res.diverged_step is not None
    row = res.row()
    assert row["status"] == "diverged" and 0 <= row["diverged_step"] < 50
    assert row["dt_limit"] == pytest.approx(2 / 10, rel=0.01)  # 2/ω, ω = √(k/m) = 10
    assert sorted(p.name for p in Path(osc).parent.iterdir()) == ["osc.rules"]  # no files


def test_a_bench_error_is_the_distance_to_the_analytic_solution(osc: str) -> None:
    """Symplectic Euler on x'' = -ω²(x - l0), hand-integrated here, against the exact
    cos(ωt): the bench's final error (against its RK4 reference) is that distance."""
    spec = BenchSpec(osc, integrators=["symplectic_euler"], dts=[0.02], t_end=1.0,
                     frames=10)
    row = run_bench(spec, Executor(workers=1)).rows[0]
    x, v, w2, dt = 0.1, 0.0, 100.0, 0.02
    for _ in range(50):
        v -= dt * w2 * x
        x += dt * v
    exact = 0.1 * math.cos(10.0 * 1.0)
    assert row["steps"] == 50 and row["dt"] == pytest.approx(0.02)
    assert row["final_max"] == pytest.approx(abs(x - exact), rel=1e-3)
    assert row["force_evaluations"] == 50 and row["evals_per_sim_s"] == pytest.approx(50)


def test_bench_errors_converge_at_each_integrators_order(osc: str) -> None:
    spec = BenchSpec(osc, integrators=["symplectic_euler", "verlet", "rk4"],
                     dts=[0.02, 0.01], t_end=1.0, frames=10)
    rows = run_bench(spec, Executor(workers=1)).rows
    for name, order in (("symplectic_euler", 1), ("verlet", 2), ("rk4", 4)):
        coarse, fine = sorted((r for r in rows if r["integrator"] == name),
                              key=lambda r: -r["dt"])
        rate = math.log2(coarse["frames_max"] / fine["frames_max"])
        assert rate == pytest.approx(order, abs=0.3), name


# ----------------------------------------------------------------------------- sweeps


def _same(rows_a: list[dict], rows_b: list[dict]) -> None:
    keys = ["index", "ks", "status", "diverged_step", "steps", "t", "force_evaluations",
            "dt_limit"]
    assert [{k: r.get(k) for k in keys} for r in rows_a] == \
        [{k: r.get(k) for k in keys} for r in rows_b]


def _points(out: Path) -> list[Point]:
    return sweep_points(ROPE, None, {"ks": [500.0, 1e6]}, out, Point(0, ROPE, steps=30))


def test_sweep_writes_one_folder_per_point_and_resumes(tmp_path: Path) -> None:
    res = run_sweep(_points(tmp_path), tmp_path, Executor(workers=1))
    assert [r["status"] for r in res.rows] == ["ok", "diverged"]  # ks = 1e6: dt too large
    assert res.rows[1]["error"] and res.rows[1]["diverged_step"] < 30
    folders = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert folders == ["0000-ks=500", "0001-ks=1e+06"]
    assert (tmp_path / "0000-ks=500" / "out" / "rope.pvd").exists()
    table = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    with (tmp_path / "sweep.csv").open() as f:
        csv_rows = list(csv.DictReader(f))
    assert len(table) == 2 and [r["status"] for r in csv_rows] == ["ok", "diverged"]
    again = run_sweep(_points(tmp_path), tmp_path, Executor(workers=1), resume=True)
    assert again.skipped == 2
    _same(res.rows, again.rows)


@pytest.mark.slow  # two spawned workers import numba (~8 s on 2 cores)
def test_process_pool_gives_the_serial_table(tmp_path: Path) -> None:
    serial = run_sweep(_points(tmp_path / "a"), tmp_path / "a", Executor(workers=1))
    pool = run_sweep(_points(tmp_path / "b"), tmp_path / "b", Executor(workers=2))
    _same(serial.rows, pool.rows)


@pytest.mark.slow  # a LocalCluster of two workers starts in ~20 s on 2 cores
def test_dask_local_cluster_gives_the_pool_table(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed", reason="dask is optional: pip install "
                                                   "'gmrules[dask]' to run this test")
    pool = run_sweep(_points(tmp_path / "a"), tmp_path / "a", Executor(workers=2))
    dask = run_sweep(_points(tmp_path / "b"), tmp_path / "b", Executor(workers=2,
                                                                       dask="local"))
    _same(pool.rows, dask.rows)


# ------------------------------------------------------------------------------ CLI


@pytest.mark.parametrize("argv, message", [
    (["bench", ROPE, "--dt", "1e-2:1e-4:3"], "lo > hi"),
    (["bench", ROPE, "--dt", "0:1e-2:3"], "lo > 0"),
    (["bench", ROPE, "--integrators", "rk4,nope"], "unknown integrator 'nope'"),
    (["bench", ROPE, "--dt", "1e-3", "-p", "zz=1,2"], "unknown parameter 'zz'"),
    (["sweep", ROPE, "-p", "zz=1,2"], "unknown parameter 'zz'"),
    (["sweep", ROPE, "-p", "ks=1,x"], "not a number"),
    (["sweep", ROPE], "at least one -p"),
    (["run", ROPE, "--integrator", "auto"], "needs --tol"),
    (["run", ROPE, "--integrator", "rk5"], "unknown integrator 'rk5'"),
])
def test_user_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
                     tmp_path: Path) -> None:
    assert main([*argv, "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("gmrules: error:") and message in err and "Traceback" not in err


def test_an_unreachable_dask_scheduler(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("dask.distributed", reason="dask is optional")
    from gmrules.engine.study import pool

    monkeypatch.setattr(pool, "DASK_TIMEOUT_S", 1)
    code = main(["sweep", ROPE, "-p", "ks=500", "--steps", "2", "--dask",
                 "tcp://127.0.0.1:9", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1 and "cannot reach a Dask scheduler" in err and "hint:" in err


def test_bench_command_writes_table_diagram_and_front(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path, osc: str) -> None:
    code = main(["bench", osc, "--integrators", "symplectic_euler,rk4", "--dt",
                 "0.02:0.3:3", "--t-end", "4.5", "--frames", "3", "--workers", "1",
                 "--reference-dt", "2e-3",
                 "--cost", "evals", "--pick", "1e-3", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "Pareto front" in out and "--pick 0.001: rk4" in out
    rows = json.loads((tmp_path / "bench.json").read_text())["rows"]
    assert len(rows) == 6 and {"frames_max", "evals_per_sim_s", "status"} <= rows[0].keys()
    assert any(r["status"] == "diverged" for r in rows)  # dt = 0.3: ω dt = 3 > 2
    pytest.importorskip("matplotlib")
    assert (tmp_path / "bench.png").stat().st_size > 1000


def test_without_matplotlib_the_table_is_still_written(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, osc: str,
        monkeypatch: pytest.MonkeyPatch) -> None:
    from gmrules.engine.study import plots

    monkeypatch.setattr(plots, "have_matplotlib", lambda: False)
    assert main(["bench", osc, "--integrators", "rk4", "--dt", "0.05", "--t-end", "0.2",
                 "--frames", "2", "--workers", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "pip install 'gmrules[plot]'" in out and (tmp_path / "bench.csv").exists()
    assert not (tmp_path / "bench.png").exists()


def test_run_with_another_integrator(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                     osc: str) -> None:
    assert main(["run", osc, "--steps", "5", "--integrator", "rk4", "--json", "--out",
                 str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["solver"]["integrator"] == "rk4" and report["solver"]["force_evaluations"] \
        == 20


# ------------------------------------------------------- --integrator auto, stability maps

CLOTH = str(ROOT / "examples" / "hanging_cloth_provot.rules")
EXPLICIT = ["symplectic_euler", "verlet", "rk4"]


@pytest.mark.slow  # ~25 s each on 2 loaded cores: a 14-dt bench and its RK4 reference
@pytest.mark.parametrize("scene, params, steps", [(ROPE, {}, 100), (CLOTH, {"n": 4.0}, 100)])
def test_the_pilots_choice_is_within_twice_the_fronts_cost(scene: str, params: dict,
                                                           steps: int) -> None:
    """The cost is force evaluations per simulated second (stages / dt for these explicit
    schemes: deterministic on a loaded machine).  The front is a denser bench (14 dt, from
    the pilot's largest dt down to 1/64 of it) over the whole run; implicit Euler is left
    out to keep the test short (its matrix-free GMRES makes it the slowest by far)."""
    from gmrules.engine.run.scene import setup_scene
    from gmrules.engine.study.pilot import choose
    from gmrules.physics.integrators import INTEGRATORS

    tol = 1e-4
    t_end = steps * setup_scene(scene, None, params).params["dt"]
    choice = choose(scene, None, params, tol, t_end, EXPLICIT, Executor(workers=1))
    hi = max(r["dt_asked"] for r in choice.rows)
    spec = BenchSpec(scene, integrators=EXPLICIT, dts=list(np.geomspace(hi / 64, hi, 14)),
                     axes={k: [v] for k, v in params.items()}, t_end=t_end, frames=5,
                     reference_dt=hi / 64 / 8)
    rows = [r for r in run_bench(spec, Executor(workers=1)).rows
            if r["dt_limit"] is None or r["dt"] <= r["dt_limit"]]
    best = pick(rows, tol, "evals_per_sim_s", "frames_max")
    assert best is not None
    chosen = INTEGRATORS[choice.integrator].stages / choice.dt
    assert chosen <= 2.0 * best["evals_per_sim_s"], (choice.integrator, choice.dt, best)
    check = run_bench(BenchSpec(scene, integrators=[choice.integrator], dts=[choice.dt],
                                axes=spec.axes, t_end=t_end, frames=5,
                                reference_dt=spec.reference_dt), Executor(workers=1)).rows[0]
    assert check["frames_max"] <= tol  # and it reaches the tolerance on the whole run


MAP_STEPS = 300
"""Steps of a stability-map run: a mode 1 % over symplectic Euler's limit grows by
1 + 2.8 √0.01 ≈ 1.28 a step, from round-off to the energy bound in ~150 steps (measured:
300 and 1500 steps give the same critical dt here, to the bisection's 2 %)."""

UNDAMPED = {"kd": [0.0], "cv": [0.0]}
"""Without damping the predicted limit is exact theory (with it, the damped limit of
:func:`gmrules.physics.stability.critical_dt` is exact for symplectic Euler only)."""


@pytest.mark.parametrize("scene, params", [(ROPE, {}), (CLOTH, {"n": [4.0]})],
                         ids=["rope", "cloth"])
@pytest.mark.parametrize("integrator", EXPLICIT)
def test_predicted_critical_dt_within_10_percent_of_the_observed(
        scene: str, params: dict, integrator: str) -> None:
    """Observed: the smallest dt a bisection (to 2 %) finds diverging within MAP_STEPS
    steps (the guard, or a kinetic energy above ENERGY_BOUND times what the start can
    supply); predicted: the runner's ω_max estimate."""
    from gmrules.engine.study.stability_map import run_map

    res = run_map(scene, None, [integrator], [1e-4, 4e-4, 1.6e-3, 6.4e-3, 2.56e-2],
                  {**params, **UNDAMPED}, MAP_STEPS, Executor(workers=1), rel=0.02)
    (crit,) = res.critical
    assert crit["observed"] is not None, crit
    assert crit["ratio"] == pytest.approx(1.0, abs=0.10), crit


def test_implicit_euler_never_blows_up_in_the_map() -> None:
    from gmrules.engine.study.stability_map import run_map

    res = run_map(ROPE, None, ["implicit_euler", "symplectic_euler"], [1e-3, 1e-2],
                  {"ks": [5e4]}, 20, Executor(workers=1))
    implicit = [r for r in res.rows if r["integrator"] == "implicit_euler"]
    assert len(implicit) == 2 and all(r["status"] == "ok" for r in implicit)
    assert any(r["status"] == "diverged" for r in res.rows
               if r["integrator"] == "symplectic_euler")  # the same grid does blow up
    crit = [c for c in res.critical if c["integrator"] == "implicit_euler"]
    assert all(c["observed"] is None and c["note"] == "never diverged on the grid"
               for c in crit)


CHAIN = """gmap 1
use "std/mass_spring"
use "std/mass1d"

param ks = 500.0, line_density = 0.05, n = 4
param dt = 0.0005

scene chain {
    mesh polyline(n, length=1)
    init { rest_state; edge_springs_constant; segment_mass; lump_mass }
    fix  v.pos.x < 0.001
    step {
        force = vec3(gx, gy, gz) * mass
        spring
        integrate symplectic_euler
    }
    run 100 steps
}
"""


def test_a_finer_reference_mesh_is_compared_at_the_shared_vertices(tmp_path: Path) -> None:
    """A chain of 4 segments against the same chain of 8 (its vertices are every other
    one of the finer chain's): the error is finite and of the order of the mesh's own
    difference; a chain of 3 has vertices the finer one lacks and is refused."""
    scene = tmp_path / "chain.rules"
    scene.write_text(CHAIN)
    spec = BenchSpec(str(scene), integrators=["rk4"], dts=[5e-4], t_end=0.1, frames=2,
                     reference_params={"n": 8.0}, reference_dt=1e-4)
    row = run_bench(spec, Executor(workers=1)).rows[0]
    # measured 2.4e-3 m after 0.1 s of fall: the finer chain bends where the coarse cannot
    assert row["status"] == "ok" and 1e-4 < row["final_max"] < 0.05
    same = run_bench(dataclasses.replace(spec, reference_params={}),
                     Executor(workers=1)).rows[0]
    assert same["final_max"] < 1e-8  # RK4 at dt = 5e-4 against itself at 1e-4: 9e-11 m
    with pytest.raises(StudyError, match="no vertex at the initial place"):
        run_bench(dataclasses.replace(spec, axes={"n": [3.0]}), Executor(workers=1))


def test_run_integrator_auto_on_the_command_line(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path, osc: str) -> None:
    assert main(["run", osc, "--steps", "100", "--integrator", "auto", "--tol", "1e-3",
                 "--json", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert "--integrator auto:" in captured.err
    assert report["solver"]["integrator"] in [*EXPLICIT, "implicit_euler"]
    assert report["t"] == pytest.approx(100 * 2e-3)  # the run's own final time
