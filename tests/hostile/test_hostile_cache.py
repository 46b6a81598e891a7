"""The kernel cache under attack: corrupt numba files, a file in the way, a folder removed
during a run."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.compile import worker
from gmrules.engine.compile.backend_numba import source_path
from gmrules.engine.compile.cache import take_repairs
from gmrules.engine.errors import CacheError
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from scene_cases import oscillator

SCENE = oscillator(3, "run 10 steps")


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "kcache"
    monkeypatch.setenv("GMRULES_CACHE", str(folder))
    return folder


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    path = tmp_path / "osc.rules"
    path.write_text(SCENE)
    return path


def _run(scene: Path, steps: int = 10, **options: object) -> Runner:
    options.setdefault("fuse", False)
    runner = Runner(setup_scene(scene), RunOptions(steps=steps, **options))  # type: ignore[arg-type]
    runner.run()
    return runner


def _forget_loaded_kernels() -> None:
    """Drop the imported generated modules, so the next run loads them from the disk cache
    (as a new process would)."""
    for name in [n for n in sys.modules if n.startswith("gmrules_kernel_")]:
        del sys.modules[name]


@pytest.mark.parametrize(("suffix", "damage"), [(".nbi", "garbage"), (".nbc", "empty")])
def test_corrupt_numba_cache_entry_is_deleted_recompiled_and_warned_once(
        cache: Path, scene: Path, suffix: str, damage: str) -> None:
    first = _run(scene)
    entries = sorted((cache / "__pycache__").glob(f"gmk_*{suffix}"))
    assert entries, "numba wrote no cache files"
    for path in entries:
        path.write_bytes(b"\x80\x04garbage" if damage == "garbage" else b"")
    _forget_loaded_kernels()
    second = _run(scene)
    repairs = [w for w in second.report.warnings if "corrupt kernel cache" in w]
    assert len(repairs) == 1, second.report.warnings
    assert str(cache / "__pycache__") in repairs[0]
    assert "UnpicklingError" in repairs[0] or "EOFError" in repairs[0]
    assert np.array_equal(first.gmap.values("pos"), second.gmap.values("pos"))
    # the entries were written afresh: a third run loads them without a warning
    _forget_loaded_kernels()
    third = _run(scene)
    assert not [w for w in third.report.warnings if "corrupt" in w]
    assert take_repairs() == []


def test_cache_path_that_is_a_file_is_a_clear_error(
        tmp_path: Path, scene: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    for path in (blocker, blocker / "below"):
        monkeypatch.setenv("GMRULES_CACHE", str(path))
        _forget_loaded_kernels()
        assert main(["run", str(scene)]) == 1
        err = capsys.readouterr().err
        assert f"gmrules: error: kernel cache {path}: not a folder" in err
        assert "set GMRULES_CACHE to a folder you can write" in err
        assert "Traceback" not in err


def test_cache_error_is_raised_by_the_library(tmp_path: Path, scene: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("GMRULES_CACHE", str(blocker))
    _forget_loaded_kernels()
    with pytest.raises(CacheError) as info:
        _run(scene)
    assert info.value.path == str(blocker)


def test_cache_folder_deleted_before_the_kernels_compile(cache: Path, scene: Path) -> None:
    _run(scene)
    runner = Runner(setup_scene(scene), RunOptions(steps=10, fuse=False))
    shutil.rmtree(cache)
    _forget_loaded_kernels()
    runner.run()
    assert runner.step == 10
    assert any(cache.glob("gmk_*.py"))


def test_cache_folder_deleted_during_a_run(cache: Path, scene: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    real = worker.BackgroundCompile

    def removed_first(*args: object, **kwargs: object) -> worker.BackgroundCompile:
        shutil.rmtree(cache)  # deleted just as the run hands the fused step to a worker
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr("gmrules.engine.compile.fused_step.BackgroundCompile", removed_first)
    _forget_loaded_kernels()
    runner = Runner(setup_scene(scene), RunOptions(steps=150, fuse=None))
    jobs: list[worker.BackgroundCompile] = []

    def wait(done: int, total: int) -> None:
        for job in [r.program.job for r in runner.fusion.runs if r.program.job is not None]:
            job.wait()
            if job not in jobs:
                jobs.append(job)

    runner.opt.progress = wait
    runner.run()
    assert runner.step == 150 and jobs
    failed = [w for w in runner.report.warnings if "could not be compiled" in w]
    assert len(failed) == 1, runner.report.warnings
    assert str(cache) in failed[0] and "removed during the run" in failed[0]
    _forget_loaded_kernels()
    assert _run(scene).step == 10  # the next run recreates the folder


def test_worker_whose_source_was_removed_names_the_path(
        cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cache.mkdir()
    source = source_path("# nothing\n")
    source.unlink()
    assert worker.main([str(source), "step", "[]"]) == 1  # what the worker process runs
    err = capsys.readouterr().err
    assert str(source) in err and "removed during the run" in err
