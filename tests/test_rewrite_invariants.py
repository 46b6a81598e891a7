"""Rewrites keep the mechanics consistent: every std topological rule that applies to a
triangle cloth, applied while a van Gelder cloth (std/van_gelder springs, std/mass2d
masses) runs, keeps a body at rest at rest (|vel| ≤ 1e-9 m/s, no NaN), conserves the mass
(1e-12 relative) and the linear momentum (1e-12 relative to Σ m|v|), and leaves a valid
G-map after every step; and the ``gmrules.testing`` scene helpers that check it fail, with
a useful message, on rules or scenes that break it.

Rules: split_edge_tri, triangle_1to3, unsew_faces (std/topology2d), edge_flip (std/flip2d),
one √3 round (sqrt3_split then sqrt3_flip, std/sqrt3), refine_edge_tri and a split undone
in the same step by the collapses (std/coarsen2d: the state before the split comes back,
so the vibrating cloth's momentum too; a collapse later on drops its vertex's own velocity
and is exact only for a uniform one) for all properties; sierpinski and
remove_face remove material (mass and momentum go with it), so only at rest and validity.
split_edge leaves quadrilaterals with a straight corner, outside van Gelder's triangles.
The flips conserve momentum only for a uniform velocity: on a vibrating cloth that test is
an expected failure (see FLIP_MOMENTUM).  FEM membranes and tet solids (std/fem_tet) do
not exist yet and are not covered.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.testing import assert_conserves, assert_rest_stays_at_rest, run_checked

# A 4×3 triangle cloth (1 m × 0.75 m) at rest, no gravity, no fixed vertex.  `{uses}` is the
# file of the rule (std/flip2d before std/mass2d: its flip merges corners, whose cmass
# corner_mass recomputes); `{kick}` an init rule giving a velocity; `{apply}` the rewrite.
CLOTH = """gmap 2
{uses}
use "std/van_gelder"
use "std/mass2d"
param young = 4.0e4, thickness = 0.0005, density = 0.3, dt = 0.0005
param gx = 0, gy = 0, gz = 0
param vx = 0.0, vy = 0.0, stretch = 1.0
{extra}
# v.vel reads the velocity the step writes: an initial condition, not re-run after a rewrite
attribute kick(v: vertex) {{ v.vel = v.vel + vec3(vx, vy, 0) }}
attribute stretched(v: vertex) {{ v.pos = v.pos * stretch }}

scene cloth {{
    mesh grid(4, 3, size=(1, 0.75), tri="alternate")
    init {{ rest_state; van_gelder; corner_mass; lump_mass; kick; stretched }}
    step {{
        force = vec3(gx, gy, gz) * mass
        face_spring
        integrate symplectic_euler
        {apply}
    }}
    run {steps} steps
}}
"""
TOP2D = 'use "std/topology2d"'
COARSEN2D = 'use "std/coarsen2d"'

# (rule checked, the file it comes from, the step's apply items)
CONSERVING = {
    "split_edge_tri": (TOP2D, "apply split_edge_tri once"),
    "triangle_1to3": (TOP2D, "apply triangle_1to3 once"),
    "unsew_faces": (TOP2D, "apply unsew_faces once"),
    "edge_flip": ('use "std/flip2d"', "apply edge_flip once"),
    # one √3 round per step: every face split, then every old interior edge flipped
    "sqrt3_flip": ('use "std/sqrt3"', "apply sqrt3_split\n        apply sqrt3_flip"),
    "refine_edge_tri": (COARSEN2D, "apply refine_edge_tri once"),
    # a split, then its collapse (by whichever of the three rules fits where it was)
    "collapse_edge_tri": (COARSEN2D, "apply refine_edge_tri once\n        apply { "
                          "collapse_edge_tri; collapse_edge_tri_boundary; "
                          "collapse_edge_tri_mixed }"),
}
# rules that cut material out: a free triangle first (unsew every edge), then the rule
REMOVING = {
    "sierpinski": (TOP2D, "apply unsew_faces\n        apply sierpinski once"),
    "remove_face": (TOP2D, "apply unsew_faces\n        apply remove_face once"),
}
TOTAL = 0.3 * 0.75  # density (kg/m²) × area (m²): the cloth's mass (kg)


def _scene(tmp_path: Path, uses: str, apply: str, steps: int = 3, extra: str = "",
           params: str = "") -> Path:
    text = CLOTH.format(uses=uses, apply=apply, steps=steps, extra=extra)
    if params:
        text = text.replace("param vx = 0.0, vy = 0.0, stretch = 1.0", params)
    path = tmp_path / "cloth.rules"
    path.write_text(text)
    return path


@pytest.mark.parametrize("rule", [*CONSERVING, *REMOVING])
def test_a_cloth_at_rest_stays_at_rest_while_a_std_rule_rewrites_it(tmp_path, rerun_path, rule):
    """After every step: |vel| ≤ 1e-9 m/s, no NaN/Inf, valid; the rule applied each step."""
    uses, apply = {**CONSERVING, **REMOVING}[rule]
    run = assert_rest_stays_at_rest(_scene(tmp_path, uses, apply), rule, steps=3)
    assert run.steps == 3 and run.applied >= 3
    assert np.all(run.runner.gmap.values("vel") == 0)


def test_at_rest_on_the_numba_back_end(tmp_path):
    """The compiled kernels keep the refined cloth at rest too (|vel| ≤ 1e-9 m/s)."""
    uses, apply = CONSERVING["split_edge_tri"]
    run = assert_rest_stays_at_rest(_scene(tmp_path, uses, apply), "split_edge_tri",
                                    steps=3, backend="numba")
    assert run.applied == 3


@pytest.mark.parametrize("rule", CONSERVING)
def test_a_std_rule_conserves_the_mass_of_a_cloth(tmp_path, rerun_path, rule):
    """|Σ mass − 0.225 kg| ≤ 1e-12 relative after every step (split, flip or tear)."""
    uses, apply = CONSERVING[rule]
    run = assert_conserves(_scene(tmp_path, uses, apply), rule, "mass", steps=3)
    total = float(run.runner.gmap.values("mass").sum())
    assert abs(total - TOTAL) <= 1e-12 * TOTAL


@pytest.mark.parametrize("rule", CONSERVING)
def test_a_std_rule_conserves_the_momentum_of_a_translating_cloth(tmp_path, rule):
    """A cloth translating at (0.2, -0.1, 0) m/s: Σ m v stays M·v0 to 1e-12 relative while
    the rule splits, flips or tears it (the new vertices get the velocity and the masses
    re-lumped from their faces carry it)."""
    uses, apply = CONSERVING[rule]
    path = _scene(tmp_path, uses, apply, params="param vx = 0.2, vy = -0.1, stretch = 1.0")
    run = assert_conserves(path, rule, "momentum", steps=3)
    g = run.runner.gmap
    p = (g.values("mass")[:, None] * g.values("vel")).sum(axis=0)
    np.testing.assert_allclose(p, [0.2 * TOTAL, -0.1 * TOTAL, 0.0], rtol=0, atol=1e-14)


@pytest.mark.parametrize("rule", CONSERVING)
def test_a_std_rule_conserves_the_momentum_of_a_vibrating_cloth(tmp_path, rule):
    """A cloth stretched by 2 % and let go vibrates under its springs alone, its vertices at
    different velocities: the internal forces cancel in pairs, and the rewrite moves no
    momentum (a midpoint or barycentre split gives the new vertex the mean velocity and
    exactly the mass its corners lose; a tear splits masses and copies velocities; a flip
    re-lumps the masses of its four vertices, and the run gives the touched vertices back
    the momentum that moved): |Σ m v| ≤ 1e-12 Σ m|v| (kg·m/s) after every step."""
    uses, apply = CONSERVING[rule]
    path = _scene(tmp_path, uses, apply, steps=6,
                  params="param vx = 0.0, vy = 0.0, stretch = 1.02")
    run = assert_conserves(path, rule, "momentum", steps=6)
    vel = run.runner.gmap.values("vel")
    assert np.abs(vel).max() > 1e-3  # it does move: the check is not idle
    assert np.ptp(vel, axis=0).max() > 1e-3  # and not as one block
    assert run.applied >= 6


def test_rules_that_remove_material_do_not_conserve_mass(tmp_path):
    """remove_face takes the face's mass with it: the mass check fails, naming the step."""
    uses, apply = REMOVING["remove_face"]
    with pytest.raises(AssertionError, match=r"after step 1 \(apply remove_face\): mass is "
                                             r"not conserved"):
        assert_conserves(_scene(tmp_path, uses, apply), "remove_face", "mass", steps=3)


# ----------------------------------------------------------- the helpers on bad scenes

# split_edge_tri, as a user's own rule, with {body} for the new vertex's values
SPLIT = """rule {name}(n0: <a2>) {{
    left  {{ n0 -a0- n1:<a2> -a1- n2:<_> -a0- n3:<_> -a1- n4:<_> -a0- n5:<_> -a1- n0 }}
    right {{ n0 -a0- m0:<a2> -a1- m1:<_> -a0- m2:<_> -a1- n4 -a0- n5 -a1- n0
            n1 -a0- m3:<a2> -a1- m4:<_> -a0- m5:<_> -a1- n3 -a0- n2 -a1- n1
            m1 -a2- m4  m2 -a2- m5 }}
    m0 = mix(n0, n1, 0.5)
    {body}
}}
"""


def test_the_at_rest_check_fails_on_a_split_with_a_wrong_rest_position(tmp_path):
    """The new vertex's rest position 10 % off its placed position: the new springs' rest
    lengths are wrong, they pull, the cloth moves."""
    extra = SPLIT.format(name="split_bad_rest", body="m0.rest = n0.rest * 0.6 + n1.rest * 0.4")
    path = _scene(tmp_path, TOP2D, "apply split_bad_rest once", extra=extra)
    with pytest.raises(AssertionError, match=r"after step \d \(apply split_bad_rest\): the "
                                             r"body at rest moves: max \|vel\| = .* at "
                                             r"vertices \["):
        assert_rest_stays_at_rest(path, "split_bad_rest", steps=3)


def test_the_momentum_check_fails_on_a_split_that_stops_its_new_vertex(tmp_path):
    """The new vertex of a translating cloth gets the velocity 0 instead of the
    interpolated one: its re-lumped mass carries no momentum."""
    extra = SPLIT.format(name="split_still", body="m0.vel = vec3(0, 0, 0)")
    path = _scene(tmp_path, TOP2D, "apply split_still once", extra=extra,
                  params="param vx = 0.2, vy = -0.1, stretch = 1.0")
    with pytest.raises(AssertionError, match=r"after step 1 \(apply split_still\): momentum "
                                             r"is not conserved"):
        assert_conserves(path, "split_still", "momentum", steps=3)


def test_the_momentum_check_refuses_fixed_vertices(tmp_path):
    path = _scene(tmp_path, TOP2D, "apply unsew_faces once")
    path.write_text(path.read_text().replace("    init {", "    fix v.pos.y > 0.7\n    init {"))
    with pytest.raises(AssertionError, match="fixes vertices"):
        assert_conserves(path, "unsew_faces", "momentum", steps=1)


def test_the_checks_fail_when_the_rule_never_applies(tmp_path):
    """sierpinski needs a free triangle: on a sewn cloth it matches nothing, and a property
    of a rule that rewrote nothing is not tested."""
    path = _scene(tmp_path, TOP2D, "apply sierpinski once")
    with pytest.raises(AssertionError, match=r"apply sierpinski was never applied in 2 "
                                             r"steps"):
        assert_rest_stays_at_rest(path, "sierpinski", steps=2)
    with pytest.raises(AssertionError, match="never applied"):
        assert_conserves(path, "sierpinski", "mass", steps=2)


def test_the_checks_need_the_rule_in_the_step(tmp_path):
    path = _scene(tmp_path, TOP2D, "apply triangle_1to3 once")
    with pytest.raises(AssertionError, match=r"has no 'apply split_edge_tri' in its step"):
        assert_rest_stays_at_rest(path, "split_edge_tri", steps=1)


def test_a_nan_is_reported_with_the_step(tmp_path):
    """A split whose new vertex's rest position is its end's: a zero rest length, an
    infinite van Gelder stiffness; the run's NaN guard stops it and the helper reports
    it as a failed assertion with the step."""
    extra = SPLIT.format(name="split_bad_rest", body="m0.rest = n0.rest")
    path = _scene(tmp_path, TOP2D, "apply split_bad_rest once", extra=extra)
    with pytest.raises(AssertionError, match=r"during step 1 \(apply split_bad_rest\): .*NaN/Inf"):
        assert_rest_stays_at_rest(path, "split_bad_rest", steps=2)


def test_run_checked_calls_the_check_after_init_and_every_step(tmp_path):
    seen: list[int] = []
    run = run_checked(_scene(tmp_path, TOP2D, "apply triangle_1to3 once"), "triangle_1to3",
                      lambda g, step: seen.append(step), steps=3)
    assert seen == [0, 1, 2, 3] and run.applied == 3


def test_an_invalid_gmap_is_reported_with_the_step(tmp_path):
    """A G-map broken after init (α2 of one dart no longer an involution) is caught at the
    end of the first step, with the offending darts."""

    def corrupt(g, step: int) -> None:
        if step == 0:
            d = int(np.flatnonzero(g.alphas[2] != np.arange(g.size))[0])
            g.alphas[2, d] = d  # its partner still points at it

    with pytest.raises(AssertionError, match=r"after step 1 of 2 \(apply unsew_faces\): the "
                                             r"G-map is not valid"):
        run_checked(_scene(tmp_path, TOP2D, "apply unsew_faces once"), "unsew_faces",
                    corrupt, steps=2)
