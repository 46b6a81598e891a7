"""Loop fusion (:mod:`gmrules.engine.compile.fusion`).

- units: ``conflict``, ``fusable`` and ``touch`` on hand-built phases; ``schedule`` on the
  mass-spring shape (one loop per spring row domain, then one vertex loop) and on a
  non-local read after a same-domain write;
- properties of ``schedule`` on random phase lists: a partition of the indices, one domain
  per loop, every dependency of the original order kept, independent phases fused;
- semantics: random (consistent) phase lists simulated in the original order and in the
  scheduled order, with every loop of the schedule iterated backwards, give the same
  final state and the same values read by every body at every index.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

from gmrules.engine.compile.fusion import (
    Access,
    Phase,
    Resource,
    conflict,
    fusable,
    schedule,
    touch,
)
from hypothesis import given, settings
from hypothesis import strategies as st

PROPERTY = settings(max_examples=300, deadline=None, derandomize=True)
"""Small random cases, the same on every run."""

EDGE = (0, 2)
FACE = (0, 1)
VERTEX = (1, 2)
DOMAINS = (EDGE, FACE, VERTEX)
RESOURCES: tuple[Resource, ...] = (("emb", "a"), ("emb", "b"), ("own", 0, "k"), ("own", 1, "m"))
SIZE = 3
"""Cells per domain in the simulation."""
MOD = (1 << 61) - 1
DOMAIN_SETS = st.lists(st.sampled_from(DOMAINS), min_size=1, unique=True)
RESOURCE_SETS = st.lists(st.sampled_from(RESOURCES), unique=True, max_size=len(RESOURCES))

R = Access(read=True, local=True)
RN = Access(read=True, local=False)
W = Access(write=True, local=True)
WN = Access(write=True, local=False)
RW = Access(read=True, write=True, local=True)
RWN = Access(read=True, write=True, local=False)
POS, VEL, FORCE = ("emb", "pos"), ("emb", "vel"), ("emb", "force")
MASS, FIXED = ("emb", "mass"), ("emb", "fixed")


def ph(domain: tuple[int, ...], access: dict[Resource, Access], kind: str = "rows") -> Phase:
    """A phase with no body, over ``n`` cells."""
    return Phase(kind, domain, "n", (), None, access)


# --- conflict, fusable, touch -------------------------------------------------------------


def test_conflict_read_read_is_none() -> None:
    assert not conflict(ph(VERTEX, {POS: RN}), ph(VERTEX, {POS: R}))


def test_conflict_write_then_read_or_write() -> None:
    assert conflict(ph(VERTEX, {POS: W}), ph(VERTEX, {POS: R}))
    assert conflict(ph(VERTEX, {POS: R}), ph(VERTEX, {POS: W}))
    assert conflict(ph(VERTEX, {POS: W}), ph(EDGE, {POS: WN}))


def test_conflict_disjoint_resources() -> None:
    assert not conflict(ph(VERTEX, {POS: W}), ph(VERTEX, {VEL: RW}))


def test_fusable_needs_same_domain() -> None:
    assert not fusable(ph(VERTEX, {POS: R}), ph(EDGE, {VEL: R}))
    assert not fusable(ph(VERTEX, {}), ph(FACE, {}))


def test_fusable_shared_write_only_when_both_local() -> None:
    assert fusable(ph(VERTEX, {FORCE: W}), ph(VERTEX, {FORCE: RW}))
    assert not fusable(ph(VERTEX, {FORCE: W}), ph(VERTEX, {FORCE: RN}))
    assert not fusable(ph(VERTEX, {FORCE: WN}), ph(VERTEX, {FORCE: R}))
    assert not fusable(ph(VERTEX, {FORCE: WN}), ph(VERTEX, {FORCE: WN}))


def test_fusable_read_only_sharing_non_local() -> None:
    assert fusable(ph(EDGE, {POS: RN, ("own", 0): WN}), ph(EDGE, {POS: RN, ("own", 1): WN}))


def test_touch_accumulates() -> None:
    access: dict[Resource, Access] = {}
    touch(access, POS, read=True)
    assert access[POS] == Access(read=True, write=False, local=True)
    touch(access, POS, write=True)
    assert access[POS] == Access(read=True, write=True, local=True)
    touch(access, POS, read=True, local=False)
    assert access[POS] == Access(read=True, write=True, local=False)
    touch(access, POS, write=True, local=True)
    assert access[POS] == Access(read=True, write=True, local=False)
    touch(access, VEL)
    assert access[VEL] == Access(read=False, write=False, local=True)


# --- schedule on hand-built steps ---------------------------------------------------------


def mass_spring(spring_domains: Sequence[tuple[int, ...]]) -> list[Phase]:
    """``force = ...``, one rows + combine pair per spring rule, viscosity, integrator."""
    phases = [ph(VERTEX, {FORCE: W}, "flush")]
    for s, dom in enumerate(spring_domains):
        own = ("own", s, "k")
        phases.append(ph(dom, {POS: RN, VEL: RN, own: WN}, "rows"))
        phases.append(ph(VERTEX, {own: RN, FORCE: RW}, "combine"))
    phases.append(ph(VERTEX, {VEL: R, FORCE: RW}, "rows"))
    phases.append(ph(VERTEX, {FORCE: R, MASS: R, FIXED: R, POS: RW, VEL: RW}, "integrate"))
    return phases


def test_schedule_mass_spring() -> None:
    spring_domains = [EDGE, FACE, EDGE]
    phases = mass_spring(spring_domains)
    groups = schedule(phases)
    assert len(groups) == len(set(spring_domains)) + 1
    rows = [i for i, p in enumerate(phases) if p.domain != VERTEX]
    assert groups[-1] == [i for i, p in enumerate(phases) if p.domain == VERTEX]
    assert sorted(i for g in groups[:-1] for i in g) == rows
    for g in groups[:-1]:
        assert len({phases[i].domain for i in g}) == 1


def test_schedule_non_local_read_after_write_splits() -> None:
    phases = [ph(EDGE, {POS: W}), ph(EDGE, {POS: RN, VEL: W}), ph(EDGE, {VEL: R})]
    assert schedule(phases) == [[0], [1, 2]]


def test_schedule_local_read_after_write_fuses() -> None:
    phases = [ph(EDGE, {POS: W}), ph(EDGE, {POS: R, VEL: W}), ph(EDGE, {VEL: R})]
    assert schedule(phases) == [[0, 1, 2]]


# --- random phase lists -------------------------------------------------------------------


@cache
def accesses(local_ok: bool, self_race_ok: bool) -> st.SearchStrategy[Access]:
    """One use: read and/or written; non-local read+write only if ``self_race_ok``; local
    uses (what fusion is about) weigh twice."""
    options = [RN, WN]
    if self_race_ok:
        options.append(RWN)
    if local_ok:
        options += 2 * [R, W, RW]
    return st.sampled_from(options)


@st.composite
def phase_lists(draw: st.DrawFn, consistent: bool = False) -> list[Phase]:
    """Up to 8 phases over up to 3 domains using up to 4 resources.

    ``consistent``: each resource has a home domain, only phases over it use it locally,
    and no phase both reads and writes a resource non-locally (a loop racing with itself).
    """
    pick_domain = st.sampled_from(draw(DOMAIN_SETS))
    homes = {r: draw(pick_domain) for r in RESOURCES}
    phases = []
    for _ in range(draw(st.integers(1, 8))):
        dom = draw(pick_domain)
        access = {
            r: draw(accesses(not consistent or homes[r] == dom, not consistent))
            for r in draw(RESOURCE_SETS)
        }
        phases.append(ph(dom, access))
    return phases


def group_of(groups: list[list[int]]) -> dict[int, int]:
    """Phase index -> index of its loop."""
    return {i: k for k, g in enumerate(groups) for i in g}


@PROPERTY
@given(phase_lists())
def test_schedule_partitions_indices(phases: list[Phase]) -> None:
    groups = schedule(phases)
    assert sorted(i for g in groups for i in g) == list(range(len(phases)))
    assert all(g for g in groups)


@PROPERTY
@given(phase_lists())
def test_schedule_one_domain_per_loop(phases: list[Phase]) -> None:
    for g in schedule(phases):
        assert len({phases[i].domain for i in g}) == 1


def depends(p: Phase, q: Phase) -> bool:
    """A resource one writes, the other uses (the oracle for ``conflict``)."""
    return any(a.write or q.access[r].write for r, a in p.access.items() if r in q.access)


def fused_ok(p: Phase, q: Phase) -> bool:
    """Every resource both use, one writing, is used locally by both."""
    return all(
        a.local and q.access[r].local
        for r, a in p.access.items()
        if r in q.access and (a.write or q.access[r].write)
    )


@PROPERTY
@given(phase_lists())
def test_schedule_keeps_dependencies(phases: list[Phase]) -> None:
    groups = schedule(phases)
    where = group_of(groups)
    for q in range(len(phases)):
        for p in range(q):
            if not depends(phases[p], phases[q]):
                continue
            if where[p] < where[q]:
                continue
            assert where[p] == where[q], (p, q, groups)
            g = groups[where[p]]
            assert g.index(p) < g.index(q), (p, q, groups)
            assert fused_ok(phases[p], phases[q]), (p, q, groups)


@st.composite
def independent_lists(draw: st.DrawFn) -> list[Phase]:
    """Phases over one domain that share only read resources: each resource is either
    read-only or used by a single phase."""
    dom = draw(st.sampled_from(DOMAINS))
    n = draw(st.integers(1, 8))
    owners = st.integers(-1, n - 1)  # -1: read-only
    owner = {r: draw(owners) for r in RESOURCES}
    phases = []
    for k in range(n):
        access = {}
        for r in draw(RESOURCE_SETS):
            a = draw(accesses(True, True))
            if owner[r] == -1:
                access[r] = Access(read=True, local=a.local)
            elif owner[r] == k:
                access[r] = a
        phases.append(ph(dom, access))
    return phases


@PROPERTY
@given(independent_lists())
def test_schedule_fuses_independent_phases(phases: list[Phase]) -> None:
    assert not any(depends(p, q) for i, p in enumerate(phases) for q in phases[i + 1:])
    assert schedule(phases) == [list(range(len(phases)))]


# --- simulation ---------------------------------------------------------------------------

State = dict[Resource, list[int]]
Seen = dict[tuple[int, int], int]


def mix(h: int, *xs: int) -> int:
    """An order-dependent hash of ``h`` and ``xs``."""
    for x in xs:
        h = (h * 1_000_003 + x + 1) % MOD
        h ^= h >> 17
    return h


def initial_state() -> State:
    return {r: [mix(k, j) for j in range(SIZE)] for k, r in enumerate(RESOURCES)}


def body(phases: Sequence[Phase], pid: int, i: int, state: State, seen: Seen) -> None:
    """Iteration ``i`` of phase ``pid``: fold what it reads into a hash (recorded in
    ``seen``), then overwrite cell ``i`` of what it writes locally and add to every cell of
    what it writes non-locally (adding commutes, so a non-local writer alone does not
    depend on its iteration order)."""
    access = phases[pid].access
    h = mix(pid, i)
    for r in RESOURCES:
        a = access.get(r)
        if a is not None and a.read:
            h = mix(h, state[r][i]) if a.local else mix(h, *state[r])
    seen[pid, i] = h
    for k, r in enumerate(RESOURCES):
        a = access.get(r)
        if a is None or not a.write:
            continue
        if a.local:
            state[r][i] = mix(h, k, i)
        else:
            cells = state[r]
            for j in range(SIZE):
                cells[j] = (cells[j] + mix(h, k, j)) % MOD


def run_loops(phases: Sequence[Phase], groups: Sequence[Sequence[int]],
              backwards: bool) -> tuple[State, Seen]:
    """Run ``groups`` as loops, each over the cells in (reversed if ``backwards``) order,
    its bodies one after the other at each cell."""
    state, seen = initial_state(), {}
    cells = range(SIZE - 1, -1, -1) if backwards else range(SIZE)
    for g in groups:
        for i in cells:
            for pid in g:
                body(phases, pid, i, state, seen)
    return state, seen


@PROPERTY
@given(phase_lists(consistent=True))
def test_schedule_computes_what_original_order_does(phases: list[Phase]) -> None:
    one_by_one = [[i] for i in range(len(phases))]
    expected = run_loops(phases, one_by_one, backwards=False)
    # the model is sound: each phase alone is a parallel loop (iteration order is moot)
    assert run_loops(phases, one_by_one, backwards=True) == expected
    assert run_loops(phases, schedule(phases), backwards=True) == expected


def test_simulation_sees_a_wrong_fusion() -> None:
    """The model catches a non-local read fused after a write (the check is not vacuous)."""
    phases = [ph(EDGE, {RESOURCES[0]: W}), ph(EDGE, {RESOURCES[0]: RN})]
    expected = run_loops(phases, [[0], [1]], backwards=False)
    assert run_loops(phases, [[0, 1]], backwards=True) != expected
    assert run_loops(phases, schedule(phases), backwards=True) == expected
