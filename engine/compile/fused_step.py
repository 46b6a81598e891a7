"""A run of consecutive numba kernels of a step, with the single-stage integrator among them
(after the force kernels, before the kernels that read the new state), as one generated
function (see :mod:`gmrules.engine.compile.fusion` for how its loops are grouped).

Running items one by one costs, per item, Python work (arguments, parameters, checks) and
at least one parallel loop.  :class:`FusedStep` pays the Python work once per step: its
arguments are gathered from the kernels themselves (their topology, hoisted values,
parameters) and only checked, not rebuilt, while the G-map's topology, its embedding arrays
and the parameters stay the same.

The generated function ``step`` fills ``bad[k]`` with the number of rows of kernel ``k``
that wrote a NaN or ±Inf value (0: all it wrote is finite), and returns the kinetic energy from the
integrator (0.0 without one), which is itself NaN or ±Inf when a position or velocity is.

Names in the generated source: a kernel's own names get the suffix ``_k`` (``t12_3``,
``prm_3``...), embeddings are the step's ``v0, v1...``, and the integrator's row function
from :mod:`gmrules.physics.fused` is imported as ``integ``.  The source is checked by
:func:`~gmrules.engine.compile.backend_numba.validate_source` like any kernel's.
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np
from gmrules.engine.compile.backend_numba import (
    arg_names,
    header,
    load_source,
    loop_lines,
    source_path,
    validate_source,
)
from gmrules.engine.compile.cache import compile_cached
from gmrules.engine.compile.fusion import Access, Phase, Resource, schedule
from gmrules.engine.compile.kernels import _GENERATIONS, Kernel, _bump, _param_array
from gmrules.engine.compile.threads import parallel_loops
from gmrules.engine.compile.worker import (
    BackgroundCompile,
    compiled_before,
    compiling_elsewhere,
    describe,
    mark_compiled,
)
from gmrules.engine.gmap import GMap
from gmrules.physics import fused as fused_rows
from gmrules.rules.ir import CLOCK_PARAMS

__all__ = ["FusedRun", "FusedStep", "fusable_integrator", "fused_runs"]

_IDENT = re.compile(r"(?<![A-Za-z0-9_.])[A-Za-z_][A-Za-z0-9_]*")
_LOCAL = re.compile(r"(?:t|c|h|ro|ri|o|k|kf|ks|u|w|a|b)[0-9]+|n|mask|prm|j|q|s|s0|s1")
_EMB = re.compile(r"v([0-9]+)")
_ROWS_DIGEST = hashlib.sha256(Path(fused_rows.__file__).read_bytes()).hexdigest()[:16]

INTEGRATOR_EMBS = (("pos", "vec3"), ("vel", "vec3"), ("force", "vec3"), ("mass", "float"),
                   ("fixed", "bool"))
"""What the integrator's row function takes, in order (mass and fixed may be absent)."""


def fusable_integrator(name: str, gmap: GMap) -> bool:
    """Whether integrator ``name`` can run inside a fused step on ``gmap``: a single-stage
    scheme with a row function, ``pos vel force`` vec3 on vertices, ``mass`` (float) and
    ``fixed`` (bool) on vertices when they exist."""
    if name not in fused_rows.ROWS:
        return False
    vertex = gmap.orbit_type("vertex")
    for emb, type_ in INTEGRATOR_EMBS:
        e = gmap.embeddings.get(emb)
        if e is None and emb in ("mass", "fixed"):
            continue
        if e is None or e.type != type_ or tuple(e.orbit) != vertex:
            return False
    return True


def _rename(line: str, k: int, embs: Mapping[int, int]) -> str:
    def sub(m: re.Match[str]) -> str:
        name = m.group(0)
        e = _EMB.fullmatch(name)
        if e is not None:
            return f"v{embs[int(e.group(1))]}"
        return f"{name}_{k}" if _LOCAL.fullmatch(name) else name

    return _IDENT.sub(sub, line)


def _own(res: Resource, k: int) -> Resource:
    return ("own", k, *res[1:]) if res[0] == "own" else res


class FusedStep:
    """Kernels of a step (and optionally the integrator among them) as one function.

    Args:
        kernels: the compiled kernels, in step order (numba back end).
        integrator: a name from :data:`gmrules.physics.fused.ROWS`, or None.
        split: how many of ``kernels`` run before the integrator (default: all of them);
            the others read the state it wrote (``spring_strain`` after the update).
        gmap: the G-map (for the vertex orbit and which integrator inputs exist).
        keep: embeddings whose values at the start of the run the function copies into
            :attr:`kept`, in the loop that first writes them, just before that write (so
            the runner needs no copy of its own for the last good frame).  Honoured only
            when every write of each into the run is local (:attr:`keeps`).

    Attributes:
        job: the background compile, while there is one (see :meth:`prepare`).
        failed: why the background compile failed, or None.
        groups: the loops, each a list of (kernel index or -1 for the integrator, phase kind).
        domains: the orbit type each loop runs over.
        parallel: whether its loops are parallel (numba ran several threads when it was
            built, see :mod:`gmrules.engine.compile.threads`).
        source: the generated source.
        compile_s: seconds spent compiling (or loading from the disk cache).
        calls: number of runs.
        seconds: measured wall time of those runs, s.
        keeps: whether ``keep`` is honoured.
        kept: name -> the values of ``keep`` embeddings before the last run's update.
    """

    def __init__(self, kernels: Sequence[Kernel], integrator: str | None, gmap: GMap,
                 keep: Sequence[str] = (), split: int | None = None) -> None:
        self.kernels = list(kernels)
        self.integrator = integrator
        self.split = len(self.kernels) if split is None else split
        self.kept: dict[str, np.ndarray] = {}
        self.compile_s = 0.0
        self.calls = 0
        self.seconds = 0.0
        self._embs: list[Resource] = []
        phases: list[Phase] = []
        owners: list[int] = []
        self._args: list[str] = []
        for k, kernel in enumerate(self.kernels):
            if k == self.split and integrator is not None:
                phases.append(self._integrator_phase(gmap))
                owners.append(-1)
            prog = kernel._program
            local = {j: self._emb(("emb", e)) for j, e in enumerate(prog.layout.embs)}
            names = arg_names(prog.layout)
            self._args += [_rename(a, k, local) for a in names if not _EMB.fullmatch(a)]
            for p in prog.phases:
                phases.append(Phase(p.kind, p.domain, _rename(p.bound, k, local),
                                    tuple(_rename(s, k, local) for s in p.lines),
                                    p.counter and _rename(p.counter, k, local),
                                    {_own(r, k): a for r, a in p.access.items()}))
                owners.append(k)
        if integrator is not None and self.split == len(self.kernels):
            phases.append(self._integrator_phase(gmap))
            owners.append(-1)
        order = schedule(phases)
        self.keep = tuple(keep) if self._keepable(keep, phases) else ()
        self.keeps = bool(self.keep)
        for name in self.keep:
            first = next(p for g in order for p in g if ("emb", name) in phases[p].access
                         and phases[p].access[("emb", name)].write)
            phases[first] = self._keeping(phases[first], name, gmap)
        self.groups = [[(owners[p], phases[p].kind) for p in g] for g in order]
        self.domains = [phases[g[0]].domain for g in order]
        self.parallel = parallel_loops()
        self.source = self._source(phases, owners, order)
        self._fn: Any = None
        self.job: BackgroundCompile | None = None
        self.failed: str | None = None
        self._token: tuple[Any, ...] | None = None
        self._clock: tuple[tuple[np.ndarray, int, str], ...] = ()
        self._call: tuple[Any, ...] = ()
        self.bad = np.zeros(max(len(self.kernels), 1), dtype=np.int64)

    # -------------------------------------------------------------------- source

    def _emb(self, res: Resource) -> int:
        if res not in self._embs:
            self._embs.append(res)
        return self._embs.index(res)

    def _integrator_phase(self, gmap: GMap) -> Phase:
        access: dict[Resource, Access] = {}
        names = []
        for emb, _ in INTEGRATOR_EMBS:
            res: Resource = ("emb", emb) if emb in gmap.embeddings else ("own", -1, emb)
            names.append(f"v{self._emb(res)}")
            access[res] = Access(read=True, write=emb in ("pos", "vel"), local=True)
        line = f"        ke += integ({', '.join(names)}, dt, i)"
        return Phase("integrate", gmap.orbit_type("vertex"), f"{names[0]}.shape[0]",
                     (line,), None, access)

    @staticmethod
    def _keepable(keep: Sequence[str], phases: Sequence[Phase]) -> bool:
        """Every name is written in the run, and only locally (then the first writer of
        each cell sees the value from before the run)."""
        for name in keep:
            uses = [p.access[("emb", name)] for p in phases if ("emb", name) in p.access]
            writes = [a for a in uses if a.write]
            if not writes or not all(a.local for a in writes):
                return False
        return bool(keep)

    def _keeping(self, phase: Phase, name: str, gmap: GMap) -> Phase:
        """``phase`` copying ``name``'s value at index i into the keep array first."""
        src = self._emb(("emb", name))
        dst = self._emb(("own", -1, "keep", name))
        shape = gmap.embeddings[name].item_shape
        sfx = [""] if not shape else [", " + ", ".join(map(str, ix))
                                      for ix in np.ndindex(*shape)]
        copy = tuple(f"        v{dst}[i{s}] = v{src}[i{s}]" for s in sfx)
        access = dict(phase.access)
        access[("own", -1, "keep", name)] = Access(write=True, local=True)
        return replace(phase, lines=copy + phase.lines, access=access)

    def _source(self, phases: list[Phase], owners: list[int], order: list[list[int]]) -> str:
        body = [f"    bad[{k}] = 0" for k in range(len(self.kernels))]
        body.append("    ke = 0.0")
        for g in order:
            group = [phases[p] for p in g]
            body += loop_lines(group, group[0].bound)
            for p in g:
                if phases[p].counter:
                    k = owners[p]
                    body.append(f"    bad[{k}] = bad[{k}] + {phases[p].counter}")
        args = [*self._args, *(f"v{j}" for j in range(len(self._embs))), "dt", "bad"]
        top = header(self.parallel)
        head = top[:5]
        if self.integrator is not None:
            row = fused_rows.ROWS[self.integrator]
            head += [f"from gmrules.physics.fused import {row} as integ",
                     f"# integrator rows: {_ROWS_DIGEST}"]
        src = "\n".join([*head, *top[5:], f"def step({', '.join(args)}):", *body,
                         "    return ke", ""])
        validate_source(src)
        return src

    # ------------------------------------------------------------------- running

    def _gather(self, gmap: GMap, params: Mapping[str, float]) -> None:
        """Build the call's arguments through the kernels (topology, values, hoisting)."""
        args: list[Any] = []
        arrays: dict[Resource, np.ndarray] = {}
        invariant: list[tuple[int, Any]] = []
        clock: list[tuple[np.ndarray, int, str]] = []
        for kernel in self.kernels:
            topo = kernel.topology(gmap)
            values = kernel._values(gmap)
            prm = _param_array(kernel.ir.params, kernel.ir.param_defaults, params,
                               kernel.ir.name)
            clock += [(prm, k, p) for k, p in enumerate(kernel.ir.params)
                      if p in CLOCK_PARAMS]
            hoisted = kernel._hoisted_values(topo, values, prm)
            args += [*kernel._program._static_args(topo), prm, *hoisted]
            arrays.update((("emb", e), a) for e, a in values.items())
            # hoisted values are kept while these write-generation entries are the same
            invariant += [(id(values[e]), _GENERATIONS.get(id(values[e])))
                          for e in kernel.ir.invariant if e in values]
        n = gmap.count_cells("vertex")
        for res in self._embs:
            if res in arrays or res[:3] == ("own", -1, "keep"):
                continue
            if res[0] == "emb":
                emb = gmap.embedding(res[1])
                if not (emb.values.flags.c_contiguous and emb.values.flags.writeable):
                    emb.values = np.ascontiguousarray(emb.values).copy()
                arrays[res] = emb.values
            else:
                arrays[res] = np.ones(n) if res[-1] == "mass" else np.zeros(n, dtype=np.bool_)
        for name in self.keep:
            self.kept[name] = arrays[("own", -1, "keep", name)] = np.empty_like(
                arrays[("emb", name)])
        args += [arrays[r] for r in self._embs]
        args += [float(params["dt"]) if self.integrator is not None else 0.0, self.bad]
        live = [(r[1], gmap.embeddings[r[1]], arrays[r]) for r in self._embs if r[0] == "emb"]
        written = [arrays[("emb", e)] for kernel in self.kernels for e in kernel.ir.writes]
        if self.integrator is not None:
            written += [arrays[("emb", "pos")], arrays[("emb", "vel")]]
        self._call = tuple(args)
        self._clock = tuple(clock)
        self._token = (gmap, gmap.version, _unclocked(params), tuple(live), tuple(invariant),
                       tuple({id(a): a for a in written}.values()))

    def _valid(self, gmap: GMap, params: Mapping[str, float]) -> bool:
        tok = self._token
        if tok is None or tok[0] is not gmap or tok[1] != gmap.version \
                or tok[2] != _unclocked(params):
            return False
        embeddings = gmap.embeddings
        for name, emb, arr in tok[3]:
            if embeddings.get(name) is not emb or emb.values is not arr:
                return False
        generations = _GENERATIONS
        return all(generations.get(k) is g for k, g in tok[4])

    def prepare(self, gmap: GMap, params: Mapping[str, float], background: bool = False
                ) -> bool:
        """Make the function ready to run; returns whether it is.

        Without ``background`` it is compiled here (or loaded from the disk cache).  With
        it, a function not compiled before is compiled by a worker process
        (:mod:`gmrules.engine.compile.worker`; none when another run's worker is compiling it
already) while the caller goes on: this returns
        False until the worker is done, then loads the result.  After a failed worker it
        stays False and :attr:`failed` says why.
        """
        if self._fn is not None:
            return True
        if self.failed is not None:
            return False
        if not self._valid(gmap, params):
            self._gather(gmap, params)
        path = source_path(self.source)
        try:
            types = describe(self._call)
        except ValueError:
            background, types = False, []
        if self.job is None and background and not compiled_before(path, "step", types):
            if compiling_elsewhere(path, "step"):  # another run's worker: wait for it
                return False
            try:
                self.job = BackgroundCompile(path, "step", types)
            except OSError as exc:  # no interpreter to start: the step stays unfused
                self.failed = f"no worker process: {exc}"
                return False
            return False
        if self.job is not None:
            if not self.job.done():
                return False
            if not self.job.ok():
                self.failed = self.job.error()
                return False
        t0 = time.perf_counter()
        fn = load_source(self.source, "step")
        compile_cached(fn, [numba.typeof(a) for a in self._call], path, "step")
        self._fn = fn
        self.compile_s = time.perf_counter() - t0
        if types and self.job is None:
            mark_compiled(path, "step", types)
        return True

    def release(self) -> None:
        """The run is over: a background compile still running goes on alone (see
        :meth:`BackgroundCompile.release`)."""
        if self.job is not None:
            self.job.release()

    def run(self, gmap: GMap, params: Mapping[str, float]) -> float:
        """Run once (compiling here first if needed, see :meth:`prepare`); returns the
        integrator's kinetic energy (J, 0.0 without one).  After the call, :attr:`bad` is
        nonzero for each kernel that wrote a NaN/±Inf value."""
        t0 = time.perf_counter()
        if not self._valid(gmap, params):
            self._gather(gmap, params)
        if self._fn is None and not self.prepare(gmap, params):
            raise RuntimeError(f"the fused step cannot run: {self.failed}")
        for prm, k, name in self._clock:  # t and step change every call, in place
            prm[k] = float(params.get(name, 0.0))
        ke = float(self._fn(*self._call))
        assert self._token is not None
        for a in self._token[5]:
            _bump(a)
        self.calls += 1
        self.seconds += time.perf_counter() - t0
        return ke


def _unclocked(params: Mapping[str, float]) -> dict[str, float]:
    """The parameters without the clock's (which are refreshed at every call instead)."""
    return {k: v for k, v in params.items() if k not in CLOCK_PARAMS}


# ------------------------------------------------------------------------ step runs

@dataclass
class FusedRun:
    """Step items run as one :class:`FusedStep`.

    Attributes:
        items: the kernel items before the integrator (all of them without one), in step
            order.
        integrate: the built-in integrate item run inside, or None.
        program: the fused function (``program.bad[k]`` is :attr:`kernel_items`\\ ``[k]``'s).
        after: the kernel items after the integrator, in step order.
        counted: calls already added to the run's report.
        counted_s: seconds of them (:attr:`FusedStep.seconds`).
    """

    items: list[Any]
    integrate: Any | None
    program: FusedStep
    after: list[Any] = field(default_factory=list)
    counted: int = 0
    counted_s: float = 0.0

    @property
    def kernel_items(self) -> list[Any]:
        """The kernel items, in step order (the integrator left out)."""
        return [*self.items, *self.after]

    @property
    def all_items(self) -> list[Any]:
        """Every item, in step order."""
        return [*self.items, *([self.integrate] if self.integrate is not None else []),
                *self.after]

    def describe(self, orbit_name: Any) -> list[str]:
        """One line per loop: its domain and the item parts it runs, in body order
        (``orbit_name(orbit) -> str`` names a domain)."""
        out = []
        domains = self.program.domains
        kernels = self.kernel_items
        for k, group in enumerate(self.program.groups):
            parts = [f"{self.integrate.name if m < 0 else kernels[m].name} ({kind})"
                     for m, kind in group]
            out.append(f"loop {k + 1} over {orbit_name(domains[k])}: {', '.join(parts)}")
        return out


def _fusable_item(item: Any) -> bool:
    kernel = item.kernel
    return (item.kind in ("rule", "assign", "integrate-rule") and kernel is not None
            and getattr(kernel.impl, "_program", None) is not None)


def fused_runs(active: Sequence[Any], gmap: GMap, keep: Sequence[str] = ()) -> list[Any]:
    """The step's items with each maximal run of numba kernel items (with a fusable
    built-in ``integrate`` after kernel items, see :func:`fusable_integrator`, and the
    kernel items right after it) replaced by a :class:`FusedRun`, when it holds two items
    or more; other items (``apply``, numpy kernels, multi-stage integrators) stay as they
    are.

    Args:
        active: the plan's kept step items (:class:`~gmrules.engine.run.scheduler.PlanItem`).
        gmap: the G-map.
        keep: passed to every :class:`FusedStep` (each says whether it :attr:`keeps`).
    """
    out: list[Any] = []
    run: list[Any] = []
    after: list[Any] = []
    integrate: list[Any] = []

    def close() -> None:
        integ = integrate[0] if integrate else None
        if len(run) + len(after) + (integ is not None) < 2:  # one item alone: not fused
            out.extend([*run, *integrate, *after])
        else:
            name = integ.name if integ is not None else None
            kernels = [i.kernel.impl for i in [*run, *after]]
            program = FusedStep(kernels, name, gmap, keep, split=len(run))
            out.append(FusedRun(list(run), integ, program, list(after)))
        run.clear()
        after.clear()
        integrate.clear()

    for item in active:
        if _fusable_item(item):
            (after if integrate else run).append(item)
        elif item.kind == "integrate" and run and not integrate and \
                fusable_integrator(item.name, gmap):
            integrate.append(item)
        else:
            close()
            out.append(item)
    close()
    return out
