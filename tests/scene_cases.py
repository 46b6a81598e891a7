"""Scene texts several test files run: a chain of springs fixed at one end."""

from __future__ import annotations

OSCILLATOR = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m

attribute spring(e: edge) {{
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}}

scene osc {{
    mesh polyline({segments}, length={length})
    fix v.pos.x < 0.5
    step {{
        force = vec3(0, 0, 0)
        spring
        integrate symplectic_euler
    }}
    {run}
}}
"""


def oscillator(segments: int = 3, run: str = "run 10 steps") -> str:
    """``segments`` springs of rest length 1 m (k = 100 N/m, 1 kg per vertex), stretched by
    10 % and fixed at x = 0, integrated by symplectic Euler at dt = 2 ms; ``run`` is the
    scene's run clause."""
    return OSCILLATOR.format(segments=segments, length=f"{1.1 * segments:.10g}", run=run)
