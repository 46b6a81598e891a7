"""``gmrules compile SCENE.rules``: fill the kernel cache, so that the scene's runs start
at once.

::

    gmrules compile SCENE.rules [--scene NAME] [--dt DT|auto] [-p k=v]... [--threads N]

It compiles what ``gmrules run`` with the same arguments would: every kernel of the scene
(init and step, with the run's serial or parallel loops, see
:mod:`gmrules.engine.compile.threads`) and the fused step, in this process and in the
foreground, by running one step on the scene with the outputs sent to a temporary folder
(nothing is written beside the scene).  It prints what it compiled, how long it took and
where the cache is (``GMRULES_CACHE``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time

from gmrules.engine.cli.run import add_scene_arguments, overrides_of, threads_argument

__all__ = ["HELP", "configure", "run"]

HELP = "compile a scene's kernels and fused step into the cache, so that its runs start at once"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules compile``."""
    add_scene_arguments(parser, fuse=False)
    threads_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Compile, then print a summary."""
    from gmrules.engine.compile.cache import ensure_folder
    from gmrules.engine.run import Runner, RunOptions
    from gmrules.engine.run.scene import setup_scene

    t0 = time.perf_counter()
    folder = ensure_folder()
    setup = setup_scene(args.scene_file, args.scene, overrides_of(args))
    with tempfile.TemporaryDirectory(prefix="gmrules-compile-") as tmp:
        options = RunOptions(steps=1, dt="auto" if args.dt == "auto" else None,
                             backend=args.backend, out_dir=tmp, fuse=True,
                             threads=args.threads, on_warning=_warn)
        runner = Runner(setup, options)
        report = runner.run()
    kernels = [i.kernel.impl for i in runner.plan.init + runner.plan.step
               if i.kernel is not None and i.kernel.backend == "numba"]
    cached = sum(1 for k in kernels if k.loaded_from_cache)
    fused = len(runner.fusion.runs)
    print(f"scene {report.scene}: {len(kernels)} kernel(s) ({cached} already in the cache) "
          f"and {fused} fused step(s) ready, {report.threads} thread(s); compiling took "
          f"{report.compile_s:.1f} s ({time.perf_counter() - t0:.1f} s in all)")
    print(f"cache: {folder}")
    return 0


def _warn(message: str) -> None:
    print(f"gmrules: warning: {message}", file=sys.stderr)
