"""No code is loaded from a place another user can write: the kernel cache folder, numba's
cache files in it, a generated source swapped after its check, the worker's working folder.

Other users are simulated with ``os.chown`` to uid 65534 and with group/other-writable modes
in temporary folders.  One compiled cache is made per module and copied into each test.
"""

from __future__ import annotations

import os
import pickle
import shutil
import stat
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from gmrules.engine.cli import main
from gmrules.engine.compile import backend_numba, worker
from gmrules.engine.compile.backend_numba import load_source, source_digest, source_path
from gmrules.engine.compile.cache import (
    check_numba_cache_dir,
    compile_cached,
    ensure_folder,
    take_removals,
)
from gmrules.engine.errors import CacheError
from gmrules.engine.run.scene import setup_scene

from .test_hostile_cache import SCENE, _forget_loaded_kernels, _run

OTHER_UID = 65534
GENERATED = "import math\n\n\ndef kernel(n):\n    return n + 1\n"

pytestmark = pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners only")


class _Planted:
    """Unpickling this creates ``path``: what a planted numba cache file could do."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return open, (str(self.path), "w")


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A kernel cache holding the scene's compiled kernels (numba back end, unfused)."""
    root = tmp_path_factory.mktemp("trusted")
    folder = root / "kcache"
    scene = root / "osc.rules"
    scene.write_text(SCENE)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GMRULES_CACHE", str(folder))
        _forget_loaded_kernels()
        _run(scene)
    yield folder


@pytest.fixture
def cache(compiled: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of :func:`compiled` as this test's ``GMRULES_CACHE``."""
    folder = tmp_path / "kcache"
    shutil.copytree(compiled, folder)
    monkeypatch.setenv("GMRULES_CACHE", str(folder))
    _forget_loaded_kernels()
    take_removals()
    return folder


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    path = tmp_path / "osc.rules"
    path.write_text(SCENE)
    return path


def _numba_files(cache: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (cache / "__pycache__").glob("gmk_*.nb[ic]")}


# ------------------------------------------------------------------------- folders

def test_cache_folders_are_created_private_whatever_the_umask(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "new" / "kcache"
    monkeypatch.setenv("GMRULES_CACHE", str(folder))
    old = os.umask(0)
    try:
        assert ensure_folder() == folder
    finally:
        os.umask(old)
    for path in (tmp_path / "new", folder, folder / "__pycache__"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o700, path


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777], ids=["group", "others", "all"])
def test_cache_folder_writable_by_others_is_refused_by_the_cli(
        cache: Path, scene: Path, mode: int, capsys: pytest.CaptureFixture[str]) -> None:
    cache.chmod(mode)
    assert main(["run", str(scene), "--steps", "1", "--fuse", "off"]) == 1
    err = capsys.readouterr().err
    assert f"gmrules: error: kernel cache {cache}: {cache} is writable by" in err
    assert f"(mode {mode:04o})" in err and f"chmod 700 {cache}" in err
    assert "Traceback" not in err


def test_cache_folder_of_another_user_is_refused(cache: Path, scene: Path) -> None:
    os.chown(cache, OTHER_UID, -1)
    with pytest.raises(CacheError) as info:
        _run(scene)
    assert info.value.path == str(cache)
    assert f"owned by uid {OTHER_UID}, not by you" in str(info.value)
    assert "set GMRULES_CACHE to a folder of your own" in str(info.value)


def test_pycache_writable_by_others_is_refused(cache: Path) -> None:
    (cache / "__pycache__").chmod(0o777)
    with pytest.raises(CacheError) as info:
        ensure_folder()
    assert info.value.path == str(cache / "__pycache__")


@pytest.mark.parametrize(("mode", "owner", "refused"), [
    (0o777, None, True),            # anyone may rename our folder away
    (0o1777, None, False),          # sticky, as /tmp: nobody else may
    (0o755, OTHER_UID, True),       # its owner may replace our folder
])
def test_folders_above_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 mode: int, owner: int | None, refused: bool) -> None:
    above = tmp_path / "above"
    above.mkdir()
    above.chmod(mode)
    if owner is not None:
        os.chown(above, owner, -1)
    monkeypatch.setenv("GMRULES_CACHE", str(above / "kcache"))
    if not refused:
        assert ensure_folder() == above / "kcache"
        return
    with pytest.raises(CacheError) as info:
        ensure_folder()
    assert info.value.path == str(above)
    assert "the folder above it" in str(info.value)


def test_default_gmrules_folder_is_checked(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("GMRULES_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    own = tmp_path / ".cache" / "gmrules"
    own.mkdir(parents=True)
    own.chmod(0o775)
    with pytest.raises(CacheError) as info:
        ensure_folder()
    assert info.value.path == str(own)
    own.chmod(0o755)
    assert ensure_folder() == own / "kernels"


def test_numba_cache_dir_writable_by_others_is_refused_before_the_mesh(
        tmp_path: Path, scene: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    shared = tmp_path / "numba-shared"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(shared))
    with pytest.raises(CacheError) as info:
        setup_scene(scene)
    assert "NUMBA_CACHE_DIR" in str(info.value) and info.value.path == str(shared)
    shared.chmod(0o700)
    check_numba_cache_dir()


def test_numba_folder_elsewhere_is_checked_before_compiling(
        cache: Path, tmp_path: Path) -> None:
    shared = tmp_path / "elsewhere"
    shared.mkdir()
    shared.chmod(0o777)
    compiled: list[object] = []

    class Dispatcher:  # a numba dispatcher whose cache is outside the kernel cache
        class _cache:  # noqa: N801
            cache_path = str(shared)

        def compile(self, types: object) -> None:
            compiled.append(types)

    with pytest.raises(CacheError) as info:
        compile_cached(Dispatcher(), [], source_path(GENERATED), "kernel")
    assert info.value.path == str(shared) and not compiled


# --------------------------------------------------------------------------- files

@pytest.mark.parametrize("how", ["owner", "mode"])
def test_planted_numba_index_is_deleted_before_numba_unpickles_it(
        cache: Path, scene: Path, tmp_path: Path, how: str) -> None:
    ran = tmp_path / "planted-code-ran"
    indexes = sorted((cache / "__pycache__").glob("gmk_*.nbi"))
    assert indexes
    for index in indexes:
        index.write_bytes(pickle.dumps(_Planted(ran)))
        if how == "owner":
            os.chown(index, OTHER_UID, -1)
        else:
            index.chmod(0o666)
    runner = _run(scene)
    assert not ran.exists(), "a planted numba cache file was unpickled"
    removed = [w for w in runner.report.warnings if "untrusted kernel cache file" in w]
    assert len(removed) == 1, runner.report.warnings
    assert str(indexes[0]) in removed[0]
    assert (f"owned by uid {OTHER_UID}" if how == "owner" else "writable by") in removed[0]
    for index in indexes:  # written afresh by numba, the user's own
        assert index.stat().st_uid == os.getuid()
        assert not index.stat().st_mode & 0o022


def test_own_cache_in_a_private_folder_is_used(cache: Path, scene: Path) -> None:
    before = _numba_files(cache)
    assert before
    runner = _run(scene)
    kernels = [i.kernel.impl for i in runner.plan.init + runner.plan.step
               if i.kernel is not None and i.kernel.backend == "numba"]
    assert kernels and all(k.loaded_from_cache for k in kernels)
    assert _numba_files(cache) == before  # nothing compiled, nothing written
    assert not [w for w in runner.report.warnings if "untrusted" in w]


def test_cache_files_are_private_whatever_the_umask(
        tmp_path: Path, scene: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "kcache"
    monkeypatch.setenv("GMRULES_CACHE", str(folder))
    _forget_loaded_kernels()
    old = os.umask(0o002)
    try:
        _run(scene, steps=1)
    finally:
        os.umask(old)
    files = [*folder.glob("gmk_*.py"), *(folder / "__pycache__").glob("gmk_*.nb[ic]")]
    assert files
    for path in files:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path


# ------------------------------------------------------------------ time of use

def test_source_swapped_after_its_check_never_runs(
        cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ran = tmp_path / "swapped-code-ran"
    real = backend_numba.source_path

    def swapped(src: str) -> Path:
        path = real(src)
        path.write_text(f"open({str(ran)!r}, 'w')\ndef kernel(n):\n    return -1\n")
        return path

    monkeypatch.setattr(backend_numba, "source_path", swapped)
    fn = load_source(GENERATED)
    assert not ran.exists(), "the swapped file was executed"
    assert fn(1) == 2  # the validated text ran


@pytest.mark.parametrize("case", ["hash", "code"])
def test_worker_refuses_a_source_it_did_not_generate(
        cache: Path, tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]) -> None:
    ran = tmp_path / "worker-code-ran"
    text = f"open({str(ran)!r}, 'w')\ndef step():\n    return 0.0\n"
    name = source_digest(GENERATED if case == "hash" else text)
    path = ensure_folder() / f"gmk_{name}.py"
    path.write_text(text)
    assert worker.main([str(path), "step", "[]"]) == 1
    err = capsys.readouterr().err
    assert not ran.exists()
    assert str(path) in err
    assert ("does not match the hash" if case == "hash" else "not generated code") in err


def test_worker_imports_nothing_from_the_working_folder(
        cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ran = tmp_path / "cwd-module-ran"
    work = tmp_path / "work"
    work.mkdir()
    (work / "numpy.py").write_text(f"open({str(ran)!r}, 'w')\nraise SystemExit(3)\n")
    monkeypatch.chdir(work)
    job = worker.BackgroundCompile(ensure_folder() / "gmk_missing.py", "step", [], max_s=60)
    try:
        job._proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        job.stop()
        raise
    assert not ran.exists(), "the worker imported numpy.py from its working folder"
    assert "removed during the run" in job.error()  # it got as far as reading the source
