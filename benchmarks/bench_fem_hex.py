"""std/fem_hex's Gauss-point rest data: recomputed each step, hoisted, or stored.

A box of ``--n``³ hexahedra (20³ = 8 000 by default, 64 000 corner rows) at a random
deformation.  The force rule ``hex_linear`` (one Gauss point per corner ``<a1,a2>``) needs,
per row, the physical shape gradients n_b = J⁻ᵀ g_b of its 8 corners and the volume element
|det J|, which depend only on ``rest``.  Three ways, timed interleaved on the same G-map and
checked to give the same forces (1e-12 relative):

- **recompute**: ``hex_linear`` compiled without hoisting (J, its inverse and the n_b every
  step);
- **hoisted**: ``hex_linear`` as a run compiles it (``rest`` invariant: J, J⁻ᵀ, |det J| and
  the n_b are computed once per topology version, then read as arrays);
- **stored**: an init rule writes n_b and |det J| into embeddings on ``<a1,a2>``
  (8 vec3 + 1 float per corner), and the step rule reads them;
- **stored J**: an init rule writes J⁻ᵀ and |det J| (a mat3 + 1 float per corner), and the
  step rule computes the n_b from them each step (compiled with only ``rest`` invariant, so
  that nothing is hoisted from the stored values): fewer bytes per row, more arithmetic;
- **per volume**: one row per hexahedron with its 8 Gauss points written out (generated
  here), hoisted like ``hex_linear``: 8 gathers of ``pos``/``rest`` and 8 force
  contributions per hexahedron instead of 64, a kernel 8 times longer.

Reported: the medians and minima of one kernel call and their ratios to **hoisted** (on a
machine shared with other jobs the minimum is the uncontended cost).

Run:  python benchmarks/bench_fem_hex.py [--n 20] [--repeat 15] [--threads N]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

PATHS = {"000": "c", "100": "c.a0", "010": "c.a1.a0", "001": "c.a2.a1.a0",
         "110": "c.a0.a1.a0", "101": "c.a2.a0.a1.a0", "011": "c.a1.a0.a2.a1.a0",
         "111": "c.a0.a1.a0.a2.a1.a0"}
GRADS = {"000": "-p, -p, -p", "100": "p, -r, -r", "010": "-r, p, -r", "001": "-r, -r, p",
         "110": "r, r, -q", "101": "r, -q, r", "011": "-q, r, r", "111": "q, q, q"}


def _stored_rules() -> str:
    """The stored variant: an init rule writing n_b and dv, a step rule reading them."""
    decl = "\n".join(f"embedding hn{b} : vec3 on <a1,a2> new default" for b in PATHS)
    consts = ("    let p = 1 / 6 + sqrt(3) / 12\n    let q = 1 / 6 - sqrt(3) / 12\n"
              "    let r = 1 / 12\n")
    jac = " + ".join(f"outer({d}.rest, vec3({GRADS[b]}))" for b, d in PATHS.items())
    store = "\n".join(f"    c.hn{b} = mul(Jit, vec3({GRADS[b]}))" for b in PATHS)
    h = " + ".join(f"outer({d}.pos - {d}.rest, c.hn{b})" for b, d in PATHS.items())
    forces = "\n".join(f"    {d}.force -= mul(S, c.hn{b})" for b, d in PATHS.items())
    nlets = "\n".join(f"    let n{b} = mul(c.hjit, vec3({GRADS[b]}))" for b in PATHS)
    hj = " + ".join(f"outer({d}.pos - {d}.rest, n{b})" for b, d in PATHS.items())
    forcesj = "\n".join(f"    {d}.force -= mul(S, n{b})" for b, d in PATHS.items())
    return f"""{decl}
embedding hdv : float on <a1,a2> new default
embedding hjit : mat3 on <a1,a2> new default
attribute hex_store(c: <a1,a2>) {{
{consts}    let J = {jac}
    let Jit = transpose(inv(J))
    c.hdv = abs(det(J))
    c.hjit = Jit
{store}
}}
attribute hex_linear_stored_j(c: <a1,a2>) {{
{consts}{nlets}
    let H = {hj}
    let eps = (H + transpose(H)) / 2
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let S = c.hdv * (2 * mu * eps + lam * trace(eps) * I3)
{forcesj}
}}
attribute hex_linear_stored(c: <a1,a2>) {{
    let H = {h}
    let eps = (H + transpose(H)) / 2
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let S = c.hdv * (2 * mu * eps + lam * trace(eps) * I3)
{forces}
}}
"""


def _vec(a: np.ndarray) -> str:
    return "vec3(" + ", ".join(repr(float(x)) for x in a) + ")"


def _per_volume_rule() -> str:
    """hex_linear with one row per volume: the 8 Gauss points (±s, ±s, ±s) written out."""
    corners = {b: np.array([2.0 * int(ch) - 1 for ch in b]) for b in PATHS}
    lines = ["attribute hex_linear_volume(c: volume) {"]
    lines += [f"    let u{b} = {d}.pos - {d}.rest" for b, d in PATHS.items()]
    lines += ["    let mu = young / (2 * (1 + poisson))",
              "    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))"]
    for k, signs in enumerate(itertools.product((-1.0, 1.0), repeat=3)):
        xi = np.array(signs) / np.sqrt(3.0)
        grads = {}
        for b, xb in corners.items():
            f = 1 + xb * xi
            grads[b] = np.array([xb[0] * f[1] * f[2], xb[1] * f[0] * f[2],
                                 xb[2] * f[0] * f[1]]) / 8
        jac = " + ".join(f"outer({d}.rest, {_vec(grads[b])})" for b, d in PATHS.items())
        lines += [f"    let J{k} = {jac}", f"    let Jit{k} = transpose(inv(J{k}))"]
        lines += [f"    let n{k}_{b} = mul(Jit{k}, {_vec(grads[b])})" for b in PATHS]
        lines.append(f"    let H{k} = " + " + ".join(f"outer(u{b}, n{k}_{b})" for b in PATHS))
        lines += [f"    let e{k} = (H{k} + transpose(H{k})) / 2",
                  f"    let S{k} = abs(det(J{k})) * (2 * mu * e{k} + lam * trace(e{k}) * I3)"]
    lines += [f"    {d}.force -= " + " + ".join(f"mul(S{k}, n{k}_{b})" for k in range(8))
              for b, d in PATHS.items()]
    return "\n".join([*lines, "}"])


def build(n: int, folder: Path) -> SceneSetup:
    path = folder / "hex.rules"
    path.write_text(f'gmap 3\nuse "std/fem_hex"\n{_stored_rules()}\n{_per_volume_rule()}\n'
                    f"scene s {{ mesh box({n}, {n}, {n}) }}\n")
    s = setup_scene(path)
    g = s.gmap
    rest = np.asarray(g.values("pos")).copy()
    g.set_values("rest", rest)
    g.set_values("pos", rest + 0.01 / n * np.random.default_rng(0).standard_normal(rest.shape))
    return s


def kernel(s: SceneSetup, name: str, invariant: frozenset[str]) -> bridge.ItemKernel:
    low = bridge.lower_item(s.symbols.attributes[name], s.symbols)
    return bridge.compile_item(low, "numba", invariant)


def measure(s: SceneSetup, repeat: int, threads: int) -> None:
    g = s.gmap
    stored_names = frozenset({"rest", "hdv", *(f"hn{b}" for b in PATHS)})
    kernel(s, "hex_store", frozenset()).run(g, s.params)
    ways = {"recompute": kernel(s, "hex_linear", frozenset()),
            "hoisted": kernel(s, "hex_linear", frozenset({"rest"})),
            "stored": kernel(s, "hex_linear_stored", stored_names),
            "stored J": kernel(s, "hex_linear_stored_j", frozenset({"rest"})),
            "per volume": kernel(s, "hex_linear_volume", frozenset({"rest"}))}
    zero = np.zeros_like(np.asarray(g.values("force")))

    def call(k: bridge.ItemKernel) -> np.ndarray:
        g.set_values("force", zero)
        k.run(g, s.params)
        return np.asarray(g.values("force")).copy()

    results = {name: call(k) for name, k in ways.items()}  # compiles, hoists once
    want = results["hoisted"]
    for name, got in results.items():
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), name
    times: dict[str, list[float]] = {name: [] for name in ways}
    for _ in range(repeat):
        for name, k in ways.items():
            g.set_values("force", zero)
            t = time.perf_counter()
            k.run(g, s.params)
            times[name].append(time.perf_counter() - t)
    med = {name: statistics.median(v) for name, v in times.items()}
    rows = g.count_cells((1, 2))
    print(f"std/fem_hex hex_linear, {g.count_cells('volume')} hexahedra, {rows} corner rows; "
          f"{os.cpu_count()} CPUs, {threads} thread(s), numba; medians of {repeat} "
          "interleaved calls")
    low = {name: min(v) for name, v in times.items()}
    for name, v in med.items():
        print(f"{name:11s}: median {1e3 * v:8.2f} ms ({v / med['hoisted']:5.2f}× hoisted), "
              f"min {1e3 * low[name]:8.2f} ms ({low[name] / low['hoisted']:5.2f}×)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="hexahedra per side")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        s = build(args.n, Path(tmp))
    with run_threads(choose_threads(s.gmap.n_darts, args.threads)) as used:
        measure(s, args.repeat, used)


if __name__ == "__main__":
    main()
