"""Resuming into another folder, options that contradict the checkpoint, odd step counts."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from gmrules.engine.errors import DivergenceError, OutputError
from gmrules.engine.run import RunOptions, run_scene


def _files(pvd: Path) -> list[str]:
    return [d.get("file") for d in ET.parse(pvd).getroot().findall("./Collection/DataSet")]


@pytest.mark.parametrize("suffix", ["pvd", "xdmf"])
def test_a_resume_into_another_out_is_a_complete_series(scene, tmp_path: Path,
                                                        suffix: str) -> None:
    path = scene(f"out/osc.{suffix}")
    ck = tmp_path / "c.npz"
    run_scene(path, options=RunOptions(backend="numpy", out_dir=tmp_path / "whole"))
    run_scene(path, options=RunOptions(backend="numpy", steps=10, out_dir=tmp_path / "a",
                                       checkpoint=ck))
    report = run_scene(path, options=RunOptions(backend="numpy", out_dir=tmp_path / "b",
                                                resume=ck))
    whole, b = tmp_path / "whole" / "out", tmp_path / "b" / "out"
    assert sorted(os.listdir(whole)) == sorted(os.listdir(b))
    for name in os.listdir(whole):  # the same bytes: the earlier frames were brought over
        assert (whole / name).read_bytes() == (b / name).read_bytes(), name
    if suffix == "pvd":
        assert all((b / f).exists() for f in _files(b / "osc.pvd"))
    assert all(p.startswith(str(b)) for p in report.outputs)
    assert sorted(os.listdir(tmp_path / "a" / "out"))  # the first part is still there


def test_a_resume_whose_earlier_frames_are_gone_says_so(scene, tmp_path: Path) -> None:
    path, ck = scene(), tmp_path / "c.npz"
    run_scene(path, options=RunOptions(backend="numpy", steps=10, out_dir=tmp_path / "a",
                                       checkpoint=ck))
    (tmp_path / "a" / "out" / "osc_000001.vtu").unlink()
    with pytest.raises(OutputError, match="earlier frames of this resumed series are missing"):
        run_scene(path, options=RunOptions(backend="numpy", out_dir=tmp_path / "b",
                                           resume=ck))


def test_the_last_good_state_is_named_by_an_absolute_path(scene, tmp_path: Path,
                                                          monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    path, ck = scene(), tmp_path / "c.npz"
    run_scene(path, overrides={"k": 1e4},
              options=RunOptions(backend="numpy", steps=2, out_dir="first", checkpoint=ck,
                                 dt=0.05))
    with pytest.raises(DivergenceError) as info:
        run_scene(path, overrides={"k": 1e4},
                  options=RunOptions(backend="numpy", steps=400, out_dir="second", resume=ck))
    assert info.value.last_good.startswith(str(tmp_path / "second" / "out"))
    assert f"written to {tmp_path / 'second' / 'out'}" in str(info.value)


def test_options_that_conflict_with_the_checkpoint(scene, cli, tmp_path: Path) -> None:
    path, ck = scene(), tmp_path / "c.npz"
    assert cli("run", path, "--steps", "10", "--checkpoint", ck)[0] == 0
    for argv, words in [(["--steps", "4"], "is at step 10, past the run's last step 4"),
                        (["--dt", "1e-3"], "--dt 0.001 conflicts with the checkpoint"),
                        (["--dt", "auto"], "--dt auto conflicts with the checkpoint"),
                        (["-p", "k=7"], "-p k conflicts with the checkpoint")]:
        code, _, err = cli("run", path, "--resume", ck, *argv)
        assert code == 1 and words in err, argv
    code, out, _ = cli("run", path, "--resume", ck, "--steps", "10", "--dt", "2e-3",
                       "-p", "k=100")
    assert code == 0 and "no output" not in out and "osc.pvd" in out
