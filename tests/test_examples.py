"""Every shipped example scene runs (few steps, through the CLI) and writes finite frames;
the tearing cloth tears within its first 300 steps and conserves mass (its whole default
run: slow); the blade cuts its cloth in two."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCENES = sorted(EXAMPLES.glob("*.rules"))


def test_the_four_examples_are_there() -> None:
    names = {p.stem for p in SCENES}
    assert {"hanging_cloth_provot", "hanging_cloth_van_gelder", "tearing_cloth",
            "rope"} <= names


def _header(path: Path) -> str:
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line)
    return "\n".join(lines)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_example_header(scene: Path) -> None:
    """Each example says what it shows, how to run it, where the output goes, how to open
    it in ParaView, and its units."""
    head = _header(scene)
    for word in ("What it shows", "gmrules run examples/", "Output:", "ParaView", "SI"):
        assert word in head, (scene.name, word)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_example_runs(scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``gmrules run SCENE --steps 5 --out TMP`` exits 0 and writes a .pvd series of finite
    .vtu frames (the first and the last)."""
    code = main(["run", str(scene), "--steps", "5", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "stability limit" not in captured.err
    series = sorted(tmp_path.rglob("*.pvd"))
    assert len(series) == 1
    frames = [series[0].parent / d.attrib["file"]
              for d in ET.parse(series[0]).getroot().iter("DataSet")]
    assert len(frames) >= 1
    for frame in frames:
        assert frame.exists()
        mesh = meshio.read(frame)
        assert mesh.points.shape[0] > 0 and np.all(np.isfinite(mesh.points))
        for name, values in mesh.point_data.items():
            assert np.all(np.isfinite(values)), name
    assert "vel" in meshio.read(frames[-1]).point_data


#: a shortened run of the shipped tearing cloth that already tears: the first rips open
#: near step 250 (2 edges), 6 edges are torn and 6 vertices split by step 300
EARLY_TEAR_STEPS = 300


def _check_tearing_cloth(tmp_path: Path, steps: int | None) -> None:
    """Run ``examples/tearing_cloth.rules`` (unchanged, its defaults but ``steps``) and check
    that it tears (edges unsewn, vertices split) and conserves the total mass to 1e-12
    relative at every step."""
    setup = setup_scene(EXAMPLES / "tearing_cloth.rules")
    runner = Runner(setup, RunOptions(out_dir=tmp_path, steps=steps))
    g0 = runner.gmap
    vertices0 = g0.count_cells("vertex")
    boundary0 = int(np.sum(np.asarray(g0.alphas)[2][g0.darts()] == g0.darts()))
    masses: list[float] = []
    runner.opt.progress = lambda d, t: masses.append(
        float(np.asarray(runner.gmap.values("mass")).sum()))
    report = runner.run()
    g = runner.gmap
    assert report.steps == (setup.run.steps if steps is None else steps)
    assert len(masses) == report.steps
    assert report.rules["unsew_faces"].applied > 0
    assert g.count_cells("vertex") > vertices0
    assert int(np.sum(np.asarray(g.alphas)[2][g.darts()] == g.darts())) > boundary0
    assert g.is_valid()
    total = setup.params["density"] * 1.0 * 1.0
    assert np.max(np.abs(np.array(masses) - total)) <= 1e-12 * total
    assert np.all(np.isfinite(np.asarray(g.values("pos"))))
    assert (tmp_path / "out" / "tearing_cloth.pvd").exists()


def test_tearing_cloth_tears_early(tmp_path: Path) -> None:
    """The shipped tearing cloth, cut to its first 300 steps, tears and conserves mass."""
    _check_tearing_cloth(tmp_path, EARLY_TEAR_STEPS)


@pytest.mark.slow
def test_tearing_cloth_tears(tmp_path: Path) -> None:
    """The tearing cloth's whole default run (2000 steps) tears and conserves mass."""
    _check_tearing_cloth(tmp_path, None)


def test_blade_cut_cuts_the_cloth_in_two(tmp_path: Path) -> None:
    """The blade (at 2 m/s, 1 m of cloth) has cut every edge of the line x = 0.5 by
    t = 0.55 s: the 17 vertices on it are split, the mass is still 0.3 kg, and no face
    links the two halves any more."""
    setup = setup_scene(EXAMPLES / "blade_cut.rules")
    runner = Runner(setup, RunOptions(steps=1100, out_dir=tmp_path))
    runner.run()
    g = runner.gmap
    assert runner.report.rules["blade"].applied == 16
    assert g.count_cells("vertex") == 17 * 17 + 17
    assert g.values("mass").sum() == pytest.approx(0.3, rel=1e-12)
    # the connected components (<a0,a1,a2> orbits): the two halves of the cut
    assert g.cell_index((0, 1, 2)).count == 2


def _static_twin(tmp_path: Path, name: str, swaps: dict[str, str], steps: int = 1,
                 **params: float) -> Runner:
    """The shipped example with each text ``old`` of ``swaps`` replaced by its ``new`` (its
    integrator by a static solve of the same forces), run for ``steps`` load steps."""
    text = (EXAMPLES / f"{name}.rules").read_text()
    for old, new in swaps.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"{name}_static.rules"
    path.write_text(text.rsplit("    run ", 1)[0] + f"    run {steps} steps\n}}\n")
    runner = Runner(setup_scene(path, overrides=params), RunOptions(out_dir=tmp_path))
    runner.run()
    return runner


@pytest.mark.slow
def test_cantilever_settles_at_the_static_sag(tmp_path: Path) -> None:
    """The co-rotational tet cantilever after 40 implicit Euler steps of 0.05 s (55 times
    the explicit limit) lies within 2 % (L2 over the displacements) of the static solve of
    the same forces (gravity ramped over 4 load steps: from rest in one, Newton stalls);
    the sag is about 0.124 m at the bottom of the tip (Euler–Bernoulli: 0.15 m)."""
    runner = Runner(setup_scene(EXAMPLES / "cantilever.rules"),
                    RunOptions(steps=40, out_dir=tmp_path))
    runner.run()
    static = _static_twin(tmp_path, "cantilever", {
        "integrate implicit_euler(tol=1e-8)": "integrate static(tol=1e-10, maxiter=50)",
        "force = vec3(gx, gy, gz) * mass":
            "force = vec3(gx, gy, gz) * mass * min(1, (step + 1) / 4)",
    }, steps=4)
    rest = runner.gmap.values("rest")
    u_i, u_s = runner.gmap.values("pos") - rest, static.gmap.values("pos") - rest
    assert np.linalg.norm(u_i - u_s) <= 2e-2 * np.linalg.norm(u_s)
    assert 0.10 < -u_s[:, 1].min() < 0.15


def test_jelly_squashes_and_settles_at_its_1g_equilibrium(tmp_path: Path) -> None:
    """The neo-Hookean jelly: under 3 g (t < 0.5 s) its top falls below 80 mm; released, it
    wobbles back, and at t = 1.5 s its top is within 1 mm of the static equilibrium under
    1 g (the remaining damped wobble); the mass is 1 kg to 1e-12."""
    runner = Runner(setup_scene(EXAMPLES / "jelly.rules"), RunOptions(out_dir=tmp_path))
    tops: list[float] = []
    runner.opt.progress = lambda d, t: tops.append(
        float(runner.gmap.values("pos")[:, 1].max()))
    runner.run()
    assert runner.gmap.values("mass").sum() == pytest.approx(1.0, rel=1e-12)
    assert min(tops[:500]) < 0.08
    static = _static_twin(tmp_path, "jelly", {
        "        viscosity\n        integrate symplectic_euler":
            "        integrate static(tol=1e-10)",
    }, t1=0.0)  # 1 g from t = 0
    top_static = float(static.gmap.values("pos")[:, 1].max())
    assert 0.09 < top_static < 0.097
    assert abs(tops[-1] - top_static) < 1e-3
