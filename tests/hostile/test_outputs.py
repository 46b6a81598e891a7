"""Hostile output paths: devices, FIFOs, folders, foreign files, unknown formats, NUL bytes,
paths outside --out, locked series, leftovers of killed runs, the umask, a full disk."""

from __future__ import annotations

import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.errors import OutputError
from gmrules.engine.mesh import write as mesh_write
from gmrules.engine.mesh.lock import SeriesLock, _start_time
from gmrules.engine.run import RunOptions, run_scene

# ------------------------------------------------------------------ item 2: what is replaced


def test_checkpoint_onto_a_fifo_is_refused_and_left_alone(scene, cli, tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "link.npz"
    link.symlink_to(fifo)
    for target in (fifo, link):
        code, _, err = cli("run", scene(), "--checkpoint", target)
        assert code == 1
        assert f"checkpoint {os.path.abspath(target)} is not a regular file" in err
        assert stat.S_ISFIFO(os.stat(target).st_mode)  # still the FIFO


def test_output_onto_a_folder_or_fifo_is_refused(scene, cli, tmp_path: Path) -> None:
    (tmp_path / "out" / "osc.pvd").mkdir(parents=True)
    code, _, err = cli("run", scene())
    assert code == 1 and f"output {tmp_path / 'out' / 'osc.pvd'} is a folder" in err
    os.mkfifo(tmp_path / "out" / "x.vtu")
    code, _, err = cli("run", scene("out/x.vtu"))
    assert code == 1 and "is not a regular file" in err


def test_foreign_files_need_overwrite(scene, cli, tmp_path: Path) -> None:
    precious = tmp_path / "notes.npz"
    precious.write_text("my thesis")
    code, _, err = cli("run", scene(), "--checkpoint", precious)
    assert code == 1 and "exists and is not a file gmrules wrote" in err and "--overwrite" in err
    assert precious.read_text() == "my thesis"
    index = tmp_path / "out" / "osc.pvd"
    index.parent.mkdir()
    index.write_text("<VTKFile type='Collection'/>")  # someone else's series
    code, _, err = cli("run", scene())
    assert code == 1 and f"output {index} exists" in err
    assert cli("run", scene(), "--checkpoint", precious, "--overwrite")[0] == 0
    assert precious.read_bytes().startswith(b"PK")
    assert cli("run", scene(), "--checkpoint", precious)[0] == 0  # now one gmrules wrote


def test_explain_writes_nothing_so_a_foreign_output_does_not_stop_it(scene, cli,
                                                                      tmp_path: Path) -> None:
    index = tmp_path / "out" / "osc.pvd"
    index.parent.mkdir()
    index.write_text("<VTKFile type='Collection'/>")  # someone else's series
    code, out, _ = cli("explain", scene())
    assert code == 0 and "run: 20 steps" in out
    assert index.read_text() == "<VTKFile type='Collection'/>"
    code, _, err = cli("run", scene())  # run still refuses to replace it
    assert code == 1 and f"output {index} exists" in err


def test_apply_does_not_replace_a_foreign_file(cli, tmp_path: Path) -> None:
    out = tmp_path / "mine.stl"
    out.write_text("solid made by hand\nendsolid\n")
    code, text, err = cli("apply", "std/topology2d", "sierpinski", "grid:2x2:tri", "-o", out)
    assert code == 1 and "exists and is not a file gmrules wrote" in err
    assert "round" not in text and out.read_text().startswith("solid made by hand")
    code, _, _ = cli("apply", "std/topology2d", "sierpinski", "grid:2x2:tri", "-o", out,
                     "--overwrite")
    assert code == 0 and len(meshio.read(out).cells[0].data) > 0


# ------------------------------------------------------------------ item 7 and 8: paths


@pytest.mark.parametrize("output", ["out/x", "x.foo", "", ".", "out/"])
def test_unknown_output_formats_fail_before_any_work(scene, cli, tmp_path: Path,
                                                     output: str) -> None:
    code, text, err = cli("run", scene(output), "--checkpoint", tmp_path / "c.npz")
    assert code == 1 and f"run ... -> {output!r}" in err
    assert ".vtu" in err and ".pvd" in err and ".obj" in err  # names the formats
    assert not (tmp_path / "c.npz").exists() and text == ""  # nothing ran


@pytest.mark.parametrize("output", ["x", "x.foo", ".", "DIR", "x.pvd"])
def test_apply_checks_its_output_before_the_rule_runs(cli, tmp_path: Path,
                                                      output: str) -> None:
    target = tmp_path / "d" if output == "DIR" else tmp_path / output
    if output == "DIR":
        target.mkdir()
    code, text, err = cli("apply", "std/topology2d", "sierpinski", "grid:2x2:tri", "-o",
                          str(target) + ("/" if output == "." else ""))
    assert code == 1 and "round" not in text
    assert "-o" in err and str(target) in err


def test_unknown_format_lists_what_meshio_writes(cli, tmp_path: Path) -> None:
    _, _, err = cli("apply", "std/topology2d", "sierpinski", "grid:2x2:tri", "-o",
                    tmp_path / "x.foo")
    for suffix in (".vtu", ".vtk", ".obj", ".stl", ".msh"):
        assert suffix in err


def test_nul_bytes_in_output_paths(scene, cli, tmp_path: Path) -> None:
    code, _, err = cli("run", scene(), "--checkpoint", f"{tmp_path}/a\0b.npz")
    assert code == 1 and "contains a NUL byte" in err
    code, _, err = cli("run", scene(), "--out", f"{tmp_path}/o\0ut")
    assert code == 1 and "--out" in err and "NUL byte" in err
    code, _, err = cli("apply", "std/topology2d", "sierpinski", "grid:2x2:tri", "-o",
                       f"{tmp_path}/a\0.vtu")
    assert code == 1 and "NUL byte" in err
    with pytest.raises(OutputError, match="NUL byte"):
        run_scene(scene("out/a\0b.pvd"), options=RunOptions(backend="numpy"))


# ------------------------------------------------------------------ item 18: --out, leftovers


def test_outputs_stay_inside_out(scene, cli, tmp_path: Path) -> None:
    path = scene("../../escaped.pvd")
    code, _, err = cli("run", path, "--out", tmp_path / "a" / "b")
    assert code == 1 and "is outside --out" in err
    assert not (tmp_path / "escaped.pvd").exists()
    code, _, err = cli("run", scene(str(tmp_path / "abs.pvd")), "--out", tmp_path / "a")
    assert code == 1 and "is outside --out" in err
    assert cli("run", scene("sub/../ok.pvd"), "--out", tmp_path / "a")[0] == 0
    assert (tmp_path / "a" / "ok.pvd").exists()


def test_stale_temporaries_of_the_series_are_removed(scene, cli, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    stale = [out / ".osc.0a1b2c3d.tmp.pvd", out / ".osc_000003.q9w8e7r6.tmp.vtu"]
    others = [out / ".other.0a1b2c3d.tmp.pvd", out / ".osc.x.0a1b2c3d.tmp.pvd"]
    for p in stale + others:
        p.write_bytes(b"x" * 1000)
    code, _, err = cli("run", scene())
    assert code == 0 and "removed 2 temporary file(s)" in err
    assert not any(p.exists() for p in stale) and all(p.exists() for p in others)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_honour_the_umask(scene, cli, tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        assert cli("run", scene(), "--checkpoint", tmp_path / "c.npz")[0] == 0
    finally:
        os.umask(old)
    files = [*(tmp_path / "out").iterdir(), tmp_path / "c.npz"]
    assert {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o666 & ~umask}


def test_a_full_disk_names_the_file(scene, cli, tmp_path: Path, monkeypatch) -> None:
    def full(*args, **kwargs) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    code, _, err = cli("run", scene(), "--checkpoint", tmp_path / "c.npz")
    assert code == 1 and f"checkpoint {tmp_path / 'c.npz'}: cannot write it" in err
    assert "No space left on device; free some space" in err
    monkeypatch.setattr(mesh_write, "write_vtu", full)  # what writes .vtu frames
    code, _, err = cli("run", scene())
    assert code == 1 and str(tmp_path / "out" / "osc_000000.vtu") in err
    assert "No space left on device; free some space" in err
    assert [p.name for p in tmp_path.glob("**/.*tmp*")] == []


def test_checkpoint_dir_says_what_to_give(scene, cli, tmp_path: Path) -> None:
    code, _, err = cli("run", scene(), "--checkpoint", tmp_path)
    assert code == 1 and f"checkpoint {tmp_path} is a folder" in err
    assert os.path.join(str(tmp_path), "NAME.npz") in err


# ------------------------------------------------------------------ item 3: the series lock


def _lock_for(path: Path, pid: int, start: str | None = None) -> Path:
    lock = SeriesLock(str(path))
    Path(lock.file).parent.mkdir(parents=True, exist_ok=True)
    import socket

    start = _start_time(pid) if start is None else start
    Path(lock.file).write_text(f"{pid} {socket.gethostname()} {start}\n")
    return Path(lock.file)


def test_a_live_lock_stops_a_second_run(scene, cli, tmp_path: Path) -> None:
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock = _lock_for(tmp_path / "out" / "osc.pvd", other.pid)
        code, _, err = cli("run", scene())
        assert code == 1
        assert f"the output series in {tmp_path / 'out'} is being written by another" in err
        assert f"pid {other.pid}" in err and "--out" in err and "--overwrite" in err
        assert not (tmp_path / "out" / "osc.pvd").exists() and lock.exists()
        code, _, err = cli("run", scene(), "--overwrite")
        assert code == 0 and "took over the lock" in err and not lock.exists()
    finally:
        other.kill()
        other.wait()


@pytest.mark.parametrize("kind", ["dead", "recycled", "garbled"])
def test_a_stale_lock_is_taken_over(scene, cli, tmp_path: Path, kind: str) -> None:
    index = tmp_path / "out" / "osc.pvd"
    if kind == "dead":
        done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True, check=True)
        lock = _lock_for(index, int(done.stdout))
    elif kind == "recycled":  # a live pid that started at another time
        lock = _lock_for(index, os.getppid(), start="1")
    else:
        lock = _lock_for(index, 0)
        lock.write_text("")
    code, _, err = cli("run", scene())
    assert code == 0 and "took over the lock" in err
    assert not lock.exists() and index.exists()


def test_two_runs_into_one_series_never_interleave(scene, tmp_path: Path) -> None:
    path = scene()
    seen: list[str] = []

    def second_run(done: int, total: int) -> None:
        if done == 7:
            with pytest.raises(OutputError, match="being written by another gmrules run"):
                run_scene(path, options=RunOptions(backend="numpy", steps=3))
            seen.append("refused")

    report = run_scene(path, options=RunOptions(backend="numpy", progress=second_run))
    assert seen == ["refused"] and report.steps == 20
    frames = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert frames == ["osc.pvd", *(f"osc_{i:06d}.vtu" for i in range(5))]
    # the lock is gone: a later run goes ahead
    assert run_scene(path, options=RunOptions(backend="numpy", steps=5)).steps == 5


def test_the_lock_is_released_when_a_run_fails(scene, cli, tmp_path: Path) -> None:
    code, _, err = cli("run", scene(), "--steps", "200", "--dt", "0.05", "-p", "k=1e4")
    assert code == 1 and "diverged" in err
    assert [p.name for p in (tmp_path / "out").glob(".*")] == []


def test_a_killed_run_leaves_nothing_in_the_way(scene, cli, tmp_path: Path) -> None:
    path = scene()
    lock = tmp_path / "out" / ".osc.pvd.lock"
    run = subprocess.Popen([sys.executable, "-m", "gmrules.engine", "run", str(path),
                            "--steps", "100000000", "--backend", "numpy", "--fuse", "off"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(600):  # until it holds the lock and has written a frame
            if run.poll() is not None or (lock.exists() and
                                          (tmp_path / "out" / "osc_000001.vtu").exists()):
                break
            time.sleep(0.05)
        assert lock.read_text().split()[0] == str(run.pid)
        code, _, err = cli("run", path, "--steps", "5")
        assert code == 1 and f"(pid {run.pid}, lock file {lock})" in err
    finally:
        run.send_signal(signal.SIGKILL)
        run.wait()
    (tmp_path / "out" / ".osc_000009.abcd1234.tmp.vtu").write_bytes(b"half a frame")
    # the killed run may itself have left one, if it died while writing a frame
    left = len(list((tmp_path / "out").glob(".osc*.tmp*")))
    assert left >= 1
    code, _, err = cli("run", path, "--steps", "5")
    assert code == 0 and "took over the lock" in err and f"removed {left} temporary" in err
    assert sorted(p.name for p in (tmp_path / "out").glob(".*")) == []


def test_a_checkpoint_lock_leaves_the_series_temporaries_alone(tmp_path: Path) -> None:
    from gmrules.engine.mesh.files import stale_temporaries

    names = [".osc.0a1b2c3d.tmp.npz", ".osc.0a1b2c3d.tmp.pvd", ".osc_000001.0a1b2c3d.tmp.vtu"]
    for name in names:
        (tmp_path / name).write_bytes(b"")
    own = stale_temporaries(str(tmp_path / "osc.npz"), frames=False)
    assert [os.path.basename(p) for p in own] == names[:1]
    series = stale_temporaries(str(tmp_path / "osc.pvd"))
    assert [os.path.basename(p) for p in series] == names[1:]
