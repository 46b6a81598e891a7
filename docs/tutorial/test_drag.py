from pathlib import Path

import gmrules
import numpy as np

HERE = Path(__file__).parent


def test_air_drag_matches_the_discrete_solution():
    # Symplectic Euler with a = g - drag v from rest: v_n = (g / drag) (1 - (1 - dt drag)^n).
    n, dt, drag, g = 100, 0.001, 2.0, -9.81
    res = gmrules.run_scene(HERE / "falling.rules", steps=n, write=False)
    expected = g / drag * (1 - (1 - dt * drag) ** n)
    vel = res.state["vel"]                              # (vertices, 3), m/s
    np.testing.assert_allclose(vel[:, 1], expected, rtol=1e-12)
    np.testing.assert_allclose(vel[:, [0, 2]], 0.0, atol=1e-15)
