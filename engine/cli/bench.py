"""``gmrules bench``: work–precision diagrams and stability maps of a scene.

::

    gmrules bench SCENE.rules [--integrators a,b,...] [--dt LO:HI:N|a,b,...] [-p k=...]...
                  [--t-end T] [--frames K] [--reference auto|REF.rules]
                  [--reference-param k=v]... [--reference-dt DT] [--error NAME]
                  [--cost wall|evals] [--pick TOL] [--out DIR] [--workers N] [--dask ADDR]
    gmrules bench SCENE.rules --stability -p ks=1e2:1e5:7 --dt 1e-5:1e-2:10 [--steps N]

The first form runs every integrator × dt × ``-p`` combination to the same final time,
compares each with its reference (:mod:`gmrules.engine.study.bench`), writes
``OUT/bench.csv``, ``OUT/bench.json`` and ``OUT/bench.png`` (the work–precision diagram;
without matplotlib, the message says how to get it) and prints the Pareto front; ``--pick
TOL`` prints the cheapest configuration with an error ≤ TOL.  The second writes
``OUT/stability.*``: each run's outcome beside the predicted limit, and the observed
against the predicted critical dt per integrator
(:mod:`gmrules.engine.study.stability_map`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gmrules.engine.cli.sweep import add_pool_arguments, executor_of, progress_line

__all__ = ["HELP", "configure", "run"]

HELP = "work-precision diagrams (error against cost per integrator and dt), stability maps"

DEFAULT_INTEGRATORS = "symplectic_euler,verlet,rk4,implicit_euler"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules bench``."""
    parser.add_argument("scene_file", metavar="SCENE", help="the .rules file holding the scene")
    parser.add_argument("--scene", metavar="NAME", help="the scene to use")
    parser.add_argument("--integrators", default=DEFAULT_INTEGRATORS, metavar="A,B,...",
                        help=f"integrators to compare (default: {DEFAULT_INTEGRATORS})")
    parser.add_argument("--dt", metavar="LO:HI:N",
                        help="time steps: LO:HI:N log-spaced, or a,b,c (default: 5 from the "
                             "scene's dt / 8 to 2 dt)")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NAME=VALUES", help="a parameter's values (a,b,c or "
                                                    "lo:hi:n); repeatable")
    parser.add_argument("--t-end", type=float, metavar="T",
                        help="final simulated time, s (default: the scene's run)")
    parser.add_argument("--frames", type=int, default=10, metavar="K",
                        help="position samples compared per run (default: 10)")
    parser.add_argument("--reference", default="auto", metavar="auto|REF.rules",
                        help="auto: RK4 at dt/64 on the same mesh; or a scene file whose "
                             "mesh holds the scene's vertices")
    parser.add_argument("--reference-param", dest="reference_params", action="append",
                        default=[], metavar="NAME=VALUE",
                        help="a parameter of the reference only (e.g. a finer n)")
    parser.add_argument("--reference-dt", type=float, metavar="DT",
                        help="the reference's time step, s (default: see --reference)")
    parser.add_argument("--error", default="frames_max",
                        choices=("frames_max", "frames_rms", "final_max", "final_rms"),
                        help="the error of the diagram, the front and --pick "
                             "(default: frames_max)")
    parser.add_argument("--cost", default="wall", choices=("wall", "evals"),
                        help="wall: step time per simulated second; evals: force "
                             "evaluations per simulated second (default: wall)")
    parser.add_argument("--pick", type=float, metavar="TOL",
                        help="print the cheapest configuration with an error <= TOL (m)")
    parser.add_argument("--stability", action="store_true",
                        help="a stability map instead: outcome of each stiffness and dt, "
                             "observed against predicted critical dt")
    parser.add_argument("--steps", type=int, default=1000, metavar="N",
                        help="--stability: steps per run (default: 1000)")
    add_pool_arguments(parser)


def _dts(args: argparse.Namespace, axes: dict[str, list[float]]) -> list[float]:
    from gmrules.engine.errors import StudyError
    from gmrules.engine.run.scene import setup_scene
    from gmrules.engine.study.axes import parse_values

    if args.dt:
        return parse_values(args.dt, "--dt", positive=True)
    setup = setup_scene(args.scene_file, args.scene, {k: v[0] for k, v in axes.items()})
    dt = setup.params.get("dt")
    if not dt:
        raise StudyError("the scene has no 'param dt'", hint="give --dt LO:HI:N")
    return parse_values(f"{dt / 8}:{2 * dt}:5", "--dt")


def run(args: argparse.Namespace) -> int:
    """Run the bench or the map; print the front (or the critical dt) and the files."""
    from gmrules.engine.run.scene import parse_overrides
    from gmrules.engine.study.axes import integrators_of, parse_axes

    axes = parse_axes(args.params)
    integrators = integrators_of(args.integrators)
    dts = _dts(args, axes)
    out = Path(args.out or f"bench-{Path(args.scene_file).stem}")
    out.mkdir(parents=True, exist_ok=True)
    if args.stability:
        return _map(args, integrators, dts, axes, out)
    from gmrules.engine.study.bench import BenchSpec, cost_column, run_bench

    spec = BenchSpec(args.scene_file, args.scene, integrators, dts, axes, args.t_end,
                     _frames(args.frames), args.reference,
                     parse_overrides(args.reference_params), args.reference_dt,
                     args.backend, args.threads)
    result = run_bench(spec, executor_of(args), progress_line)
    cost = cost_column(args.cost)
    front = result.front(cost, args.error)
    files = _write_bench(result, out, cost, args.error, list(axes), front)
    print(f"Pareto front ({args.error} against {cost}), t_end = {result.t_end:.4g} s:")
    print(_table(front, [*axes, "integrator", "dt", args.error, cost, "force_evaluations"]))
    if args.pick is not None:
        _print_pick(result.rows, args.pick, cost, args.error, list(axes))
    print("written: " + ", ".join(files))
    return 0


def _frames(k: int) -> int:
    from gmrules.engine.errors import StudyError

    if k < 1:
        raise StudyError(f"--frames must be >= 1, got {k}")
    return k


def _write_bench(result: Any, out: Path, cost: str, error: str, axes: list[str],
                 front: list[dict[str, Any]]) -> list[str]:
    from gmrules.engine.study.plots import have_matplotlib, work_precision_png
    from gmrules.engine.study.table import write_tables

    files = write_tables(result.rows, out / "bench",
                         {"t_end": result.t_end, "references": result.references,
                          "front": [r["index"] for r in front]})
    if have_matplotlib():
        files.append(work_precision_png(result.rows, cost, error, out / "bench.png",
                                        Path(out).name, axes))
    else:
        files.append("(no bench.png: matplotlib is not installed; pip install "
                     "'gmrules[plot]' and run again)")
    return files


def _print_pick(rows: list[dict[str, Any]], tol: float, cost: str, error: str,
                axes: list[str]) -> None:
    from gmrules.engine.study.metrics import pick

    best = pick(rows, tol, cost, error)
    if best is None:
        print(f"--pick {tol:g}: no configuration has {error} <= {tol:g} m")
        return
    where = "".join(f" -p {k}={best[k]:g}" for k in axes)
    print(f"--pick {tol:g}: {best['integrator']} at dt = {best['dt']:.4g} s ({error} "
          f"{best[error]:.3g} m, {cost} {best[cost]:.4g}): gmrules run SCENE --integrator "
          f"{best['integrator']} --dt {best['dt']:.6g}{where}")


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    return "" if x is None else str(x)


def _table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    cells = [cols] + [[_fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(cols))]
    return "\n".join("  " + "  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True))
                     for row in cells)


def _map(args: argparse.Namespace, integrators: list[str], dts: list[float],
         axes: dict[str, list[float]], out: Path) -> int:
    from gmrules.engine.errors import StudyError
    from gmrules.engine.study.plots import have_matplotlib, stability_png
    from gmrules.engine.study.stability_map import run_map
    from gmrules.engine.study.table import write_tables

    if args.steps < 1:
        raise StudyError(f"--steps must be >= 1, got {args.steps}")
    varied = [k for k, v in axes.items() if len(v) > 1] or list(axes)
    if not varied:
        raise StudyError("--stability needs a parameter to vary",
                         hint="e.g. -p ks=1e2:1e5:7")
    result = run_map(args.scene_file, args.scene, integrators, dts, axes, args.steps,
                     executor_of(args), progress_line, backend=args.backend)
    files = write_tables(result.rows, out / "stability",
                         {"critical": result.critical, "ratios": result.ratios(),
                          "steps": args.steps})
    files += write_tables(result.critical, out / "critical")
    if have_matplotlib():
        files.append(stability_png(result.rows, result.critical, varied[0],
                                   out / "stability.png", Path(out).name))
    else:
        files.append("(no stability.png: matplotlib is not installed; pip install "
                     "'gmrules[plot]' and run again)")
    print(f"critical dt within {args.steps} steps, observed against predicted:")
    print(_table(result.critical, [*axes, "integrator", "predicted", "observed", "ratio",
                                   "note"]))
    for integ, r in result.ratios().items():
        print(f"  {integ}: observed / predicted from {r['min']:.3f} to {r['max']:.3f}")
    print("written: " + ", ".join(files))
    return 0
