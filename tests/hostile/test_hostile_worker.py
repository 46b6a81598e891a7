"""The background compile worker: low priority, bounded in time, never an orphan beyond
its bound."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from gmrules.engine.compile import worker
from gmrules.engine.compile.backend_numba import source_path
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from scene_cases import oscillator

pytestmark = pytest.mark.skipif(not hasattr(signal, "alarm"), reason="POSIX only")



@pytest.fixture(autouse=True)
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("GMRULES_CACHE", str(tmp_path / "kcache"))
    return tmp_path / "kcache"


def _sleeper() -> Path:
    """A "generated file" the worker never finishes reading, as a compile that would run
    forever: a FIFO nobody writes to (the worker checks and validates what it reads, so
    source that merely sleeps would be refused at once)."""
    path = source_path("# nothing\n").with_name("gmk_sleeper.py")
    os.mkfifo(path)
    return path


def test_worker_runs_at_the_lowest_priority_and_ends_itself_after_its_bound() -> None:
    job = worker.BackgroundCompile(_sleeper(), "step", [], max_s=2)
    try:
        assert os.getpriority(os.PRIO_PROCESS, job.pid) == worker.NICENESS
        t0 = time.monotonic()
        code = job._proc.wait(timeout=30)
        assert code == -signal.SIGALRM
        assert time.monotonic() - t0 < 30
        assert not job.ok() and "ran out of its time" in job.error()
    finally:
        job.stop()


def test_stop_ends_a_running_worker() -> None:
    job = worker.BackgroundCompile(_sleeper(), "step", [], max_s=60)
    job.stop()
    assert job._proc.poll() is not None and job.done()


def test_no_worker_outlives_its_run_beyond_the_bound(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(worker, "MAX_SECONDS", 2)
    scene = tmp_path / "osc.rules"
    scene.write_text(SCENE_TEXT)
    runner = Runner(setup_scene(scene), RunOptions(steps=120, fuse=None))
    sleeper = _sleeper()
    real = worker.BackgroundCompile

    def slow(source: Path, func: str, types: list, max_s: float | None = None
             ) -> worker.BackgroundCompile:  # the fused step's compile never finishes
        return real(sleeper, func, types, max_s)

    monkeypatch.setattr("gmrules.engine.compile.fused_step.BackgroundCompile", slow)
    runner.run()
    jobs = [r.program.job for r in runner.fusion.runs if r.program.job is not None]
    assert jobs, "the run started no worker"
    for job in jobs:
        if job._proc.poll() is None:  # still compiling after its run: at the lowest priority
            assert os.getpriority(os.PRIO_PROCESS, job.pid) == worker.NICENESS
        try:
            assert job._proc.wait(timeout=30) == -signal.SIGALRM  # gone within its bound
        except subprocess.TimeoutExpired:
            job.stop()
            raise


def test_concurrent_runs_share_one_worker(tmp_path: Path) -> None:
    scene = tmp_path / "osc.rules"
    scene.write_text(SCENE_TEXT)
    first = Runner(setup_scene(scene), RunOptions(steps=120, fuse=None))
    first.run()
    jobs = [r.program.job for r in first.fusion.runs if r.program.job is not None]
    assert len(jobs) == 1
    other = subprocess.Popen(["sleep", "60"])  # stands for the first run's worker, still busy
    try:
        pid_file = jobs[0].source.with_name(f"{jobs[0].source.stem}.step.pid")
        jobs[0].stop()
        for marker in jobs[0].source.parent.glob("*.compiled.json"):
            marker.unlink()
        pid_file.write_text(str(other.pid))
        second = Runner(setup_scene(scene), RunOptions(steps=120, fuse=None))
        second.run()
        assert [r.program.job for r in second.fusion.runs] == [None]  # it started none
        assert second.step == 120 and not second.report.warnings
    finally:
        other.kill()
        other.wait()


SCENE_TEXT = oscillator(3, "run 10 steps")
