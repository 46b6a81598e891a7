"""The run report: measured times within the wall time, estimates marked, the JSON object
complete (also for a diverged run), --threads, gmrules compile, the compile time shown."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
from gmrules.engine.cli import main
from gmrules.engine.compile import threads
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.report import RuleStats
from gmrules.engine.run.scene import setup_scene
from scene_cases import oscillator

SCENE = oscillator(3, "run 150 steps")


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    path = tmp_path / "osc.rules"
    path.write_text(SCENE)
    return path


def test_measured_times_add_up_to_no_more_than_the_wall_time(scene: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    runner = Runner(setup_scene(scene), RunOptions(fuse=True))
    spring = next(i for i in runner.plan.active if i.name == "spring")
    run, run_kernel = spring.kernel.run, runner.run_kernel
    state = {"counted": False, "slept": False}

    def counted(*args: object, **kwargs: object) -> None:
        state["counted"] = True
        run_kernel(*args, **kwargs)  # type: ignore[arg-type]
        state["counted"] = False

    def slow_first(*args: object, **kwargs: object) -> int:
        # one slow timed call (a page fault, a busy core): the fused calls must not be
        # extrapolated from it
        if state["counted"] and not state["slept"]:
            state["slept"] = True
            time.sleep(0.05)
        return run(*args, **kwargs)

    monkeypatch.setattr(runner, "run_kernel", counted)
    monkeypatch.setattr(spring.kernel, "run", slow_first)
    report = runner.run()
    wall_ms = 1e3 * report.wall_s
    stats = report.rules.values()
    assert report.fused_calls > 0 and report.rules["spring"].est_calls == report.fused_calls
    assert sum(st.ms for st in stats) + report.fused_ms <= wall_ms
    assert sum(st.total_ms for st in stats) <= wall_ms
    assert report.rules["spring"].ms >= 50.0  # the slow call is measured, not hidden
    text = report.format()
    assert "~" in text and "estimated" in text
    row = next(line for line in text.splitlines() if line.strip().startswith("spring"))
    assert "~" in row


def test_rule_json_says_which_times_are_estimates() -> None:
    st = RuleStats(rows=4, calls=10, ms=2.0, applied=3, est_calls=8, est_ms=4.0)
    assert st.as_json() == {"rows": 4, "calls": 10, "ms": 6.0, "ms_measured": 2.0,
                            "ms_estimated": True, "applied": 3}
    assert RuleStats(calls=2, ms=1.0).as_json()["ms_estimated"] is False
    assert st.mean_ms == 1.0


def _json(capsys: pytest.CaptureFixture[str], *argv: str, code: int = 0) -> dict:
    assert main(["run", *argv, "--json"]) == code
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_json_carries_what_the_text_report_shows(scene: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    data = _json(capsys, str(scene), "--fuse", "on", "--dt", "0.5", "--steps", "3")
    assert data["warnings"] and "above the stability limit" in data["warnings"][0]
    st = data["stability"][0]
    assert st["step"] == 0 and st["ok"] is False and st["integrator"] == "symplectic_euler"
    assert st["omega_max"] > 0 and "limit" in st["text"]
    assert data["fused"] and data["fused"][0].startswith("loop 1 over")
    assert data["fused_calls"] > 0 and data["fused_ms"] > 0
    assert data["solver"] == {"integrator": "symplectic_euler", "order": 1, "stages": 1,
                              "force_evaluations": 3}
    assert data["rules"]["spring"]["ms_estimated"] is True
    assert data["diverged"] is None and data["threads"] == 1


def test_diverged_run_prints_its_json_and_exits_1(scene: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(scene), "--steps", "200", "--dt", "0.05", "-p", "k=1e4",
                 "--json"]) == 1
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    div = data["diverged"]
    assert set(div) == {"step", "t", "rule", "embedding", "cells", "message", "last_good"}
    assert div["step"] == data["steps"] and div["rule"] == "symplectic_euler"
    assert div["t"] == pytest.approx(div["step"] * 0.05)
    assert div["embedding"] in ("pos", "vel") and div["cells"]
    assert div["last_good"] and Path(div["last_good"]).exists()
    assert "diverged at step" in div["message"]
    assert "gmrules: error: the simulation diverged" in captured.err
    assert "Traceback" not in captured.err


def test_threads_option_is_checked(scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cores = threads.available_cores()
    for bad in ("0", str(cores + 1)):
        assert main(["run", str(scene), "--threads", bad]) == 1
        err = capsys.readouterr().err
        assert f"gmrules: error: --threads {bad}: expected a count from 1 to {cores}" in err
    data = _json(capsys, str(scene), "--threads", str(cores), "--steps", "3")
    assert data["threads"] == cores


def test_small_runs_get_serial_loops_large_ones_parallel(scene: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    if threads.available_cores() < 2:
        pytest.skip("one core")
    small = Runner(setup_scene(scene), RunOptions(steps=3, fuse=True))
    assert small.run().threads == 1
    assert all(not s.program.parallel for s in small.fusion.runs)
    assert "parallel=False" in small.fusion.runs[0].program.source
    monkeypatch.setattr(threads, "PARALLEL_MIN_DARTS", 0)
    large = Runner(setup_scene(scene), RunOptions(steps=3, fuse=True))
    assert large.run().threads == threads.available_cores()
    assert all(s.program.parallel for s in large.fusion.runs)
    assert small.gmap.values("pos").tolist() == large.gmap.values("pos").tolist()


def test_compile_command_fills_the_cache(scene: Path, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("GMRULES_CACHE", str(tmp_path / "kc"))
    assert main(["compile", str(scene)]) == 0
    out = capsys.readouterr().out
    assert "2 kernel(s) (0 already in the cache) and 1 fused step(s) ready" in out
    assert str(tmp_path / "kc") in out
    assert not (scene.parent / "out").exists()
    assert list((tmp_path / "kc").glob("*.step.compiled.json"))
    for name in [n for n in sys.modules if n.startswith("gmrules_kernel_")]:
        del sys.modules[name]  # as in a new process
    assert main(["compile", str(scene)]) == 0
    assert "2 kernel(s) (2 already in the cache)" in capsys.readouterr().out


def test_summary_names_a_long_compile(scene: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from gmrules.engine.cli import run as cli_run

    monkeypatch.setattr(cli_run, "SHOW_COMPILE_S", -1.0)
    assert main(["run", str(scene), "--steps", "2"]) == 0
    assert "(compiling " in capsys.readouterr().out
    monkeypatch.setattr(cli_run, "SHOW_COMPILE_S", 1e9)
    assert main(["run", str(scene), "--steps", "2"]) == 0
    assert "(compiling " not in capsys.readouterr().out
