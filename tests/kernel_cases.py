"""Rules and G-maps shared by the kernel tests (imported by test_kernels and
test_backends_agree)."""

from __future__ import annotations

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid
from gmrules.rules import ast
from gmrules.rules.compile import lower_attribute, lower_whole_assign
from gmrules.rules.ir import KernelIR
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect

SRC = """gmap 2
param dt = 0.01, stiff = 50, damp = 0.5
embedding pos : vec3 on vertex
embedding rest : vec3 on vertex
embedding vel : vec3 on vertex
embedding force : vec3 on vertex
embedding mass : float on vertex
embedding fixed : bool on vertex
embedding deg : int on vertex
embedding s : float on vertex
embedding lo : float on vertex
embedding hi : float on vertex
embedding smooth : vec3 on vertex
embedding k : float on <a0>
embedding l0 : float on <a0>
embedding cm : float on <a1>
embedding area : float on face
embedding F : mat3 on face

attribute spring(e: <a0>) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = e.k * (L - e.l0) * d / L
    e.force += f
    e.a0.force -= f
}
attribute rest_spring(e: <a0>) when e.k > 0.3 {
    let d = e.a0.pos - e.pos
    let L0 = norm(e.a0.rest - e.rest)
    let f = stiff * (norm(d) - L0) * normalize(d)
    e.force += f
    e.a0.force -= f
}
attribute symplectic_euler(v: vertex) when not v.fixed {
    let vn = v.vel + dt * v.force / v.mass
    v.vel = vn
    v.pos = v.pos + dt * vn
}
attribute swap(v: vertex) { v.pos = v.a0.pos }
attribute extremes(e: <a0>) when e.l0 < 0.9 { e.lo min= e.k  e.a0.hi max= e.l0 * 2 }
attribute corner(c: <a1>) { c.cm = c.mass / count(c.<a1,a2>.cm) }
attribute faces(f: face) {
    let e1 = f.a0.pos - f.pos
    let e2 = f.a1.a0.pos - f.pos
    let M = mat3(e1, e2, cross(e1, e2)) + f.F * 0.5
    let R = qr_rotation(M + I3 * 3)
    f.area = norm(cross(e1, e2)) / 2 + det(M) + trace(mul(transpose(R), R)) + norm(M)
    f.F = inv(M + I3 * 4) + outer(e1, e2) - diag(e1) + mul(f.F, M) / 10 - M * M
}
attribute spectral(f: face) {
    let e1 = f.a0.pos - f.pos
    let e2 = f.a1.a0.pos - f.pos
    let M = diag(vec3(1, 2, 3)) + (mat3(e1, e2, cross(e1, e2)) + f.F) * 0.05
    let S = M + transpose(M)
    f.area = dot(eigvalsh(S), vec3(1, 2, 3)) + trace(polar(M))
    f.F = eigh(S) + polar(M) * 2 + polar(-M)
}
attribute features(v: vertex) when v.mass > 0.2 or v.fixed {
    let c = sum(v.<a1,a2>.k)
    let m = mean(v.<a0,a1>.pos)
    let mx = max(v.<a1,a2>.l0)
    let mn = min(v.<a0,a1>.pos)
    let x = if(v.pos.x > 0.5, v.pos, -v.pos)
    let w = v.mass
    v.s = c + count(v.<a1,a2>.cm) + mx * mn.y + sqrt(abs(w)) + exp(-w) + log(1 + w)
        + acos(clamp(w, -1, 1)) + atan2(v.pos.y, v.pos.x + 1) + sin(w) * cos(w) + tan(0.3)
        + asin(0.2) + atan(w) + floor(w * 3) + w ^ 1.5 + min(w, 0.5) + max(v.deg, 2)
        + float(v.deg) / 3 + pi + mean(v.<a1,a2>.deg) + sum(v.<a0,a1>.mass) / 4
    v.smooth = x + m * 2 - clamp(v.pos, 0.2, 0.8) + abs(v.vel) + sqrt(abs(v.vel))
        + min(v.pos, v.vel) + max(v.pos, v.vel) + vec3(1, 2, 3) * dot(v.pos, v.vel)
        + mul(v.pos, I3) + dot(I3 * 2, v.vel) + v.pos ^ 2 + v.vel / v.pos - 2 / v.vel
    v.deg = v.deg * 2 + 1 - count(v.<a1,a2>.k) + sum(v.<a1,a2>.deg)
    v.fixed = not v.fixed and (v.pos.y < 0.5 or v.deg == 3) and v.pos.x != 0.25
}
attribute centred(v: vertex) when v.mass > 0.15 {
    let before = v.s
    v.s = v.s * 2 + v.a0.s
    v.smooth = v.smooth + v.s * v.a1.a0.pos - v.a0.smooth + sum(v.<a0,a1>.s) * v.a2.smooth
    v.force += v.s * v.vel
    v.a0.force -= v.smooth * before
    v.lo = v.s + v.a1.s + v.a0.a1.s + max(v.<a1,a2>.s)
}
scene sc {
    step { force = vec3(0, -9.81, 0) * mass  vel -= vel * damp }
}
"""

NUMBA_RULES = ("spring", "rest_spring", "symplectic_euler", "swap", "extremes", "corner",
               "faces", "spectral", "features", "centred")


def symbols() -> Symbols:
    s = collect([parse(SRC)])
    assert not s.diagnostics, s.diagnostics
    return s


def kernel_ir(s: Symbols, name: str) -> KernelIR:
    return lower_attribute(s.attributes[name], s)


def whole_irs(s: Symbols) -> list[KernelIR]:
    items = s.scenes["sc"].items[0].items
    return [lower_whole_assign(i, s) for i in items if isinstance(i, ast.WholeAssign)]


def random_gmap(s: Symbols, w: int = 4, h: int = 3, seed: int = 0, tri: str | None = None
                ) -> GMap:
    """A grid with random values on every declared embedding."""
    rng = np.random.default_rng(seed)
    g = grid(w, h, tri=tri)
    g.values("pos")[:] += rng.uniform(-0.05, 0.05, g.values("pos").shape)
    for name, info in s.embeddings.items():
        if name == "pos":
            continue
        count = g.count_cells(info.orbit)
        shape = {"vec3": (count, 3), "mat3": (count, 3, 3)}.get(info.type, (count,))
        if info.type == "bool":
            vals = rng.random(shape) < 0.3
        elif info.type == "int":
            vals = rng.integers(0, 5, shape)
        else:
            vals = rng.uniform(0.1, 1.0, shape)
        g.add_embedding(name, info.type, info.orbit, values=vals)
    return g


def snapshot(g: GMap) -> dict[str, np.ndarray]:
    return {n: g.values(n).copy() for n in g.embeddings}
