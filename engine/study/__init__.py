"""The study room: a scene run over a grid of settings, and what the runs say together.

:mod:`~.axes` parses the grid (``--dt 1e-4:1e-2:8``, ``-p k=1e2,1e3``, integrator lists);
:mod:`~.point` runs one point of it and returns its row; :mod:`~.pool` runs many points in
this process, a process pool or on a Dask cluster (:mod:`~.sweep` is ``gmrules sweep``:
the Cartesian product, one folder per point, ``--resume``); :mod:`~.reference`,
:mod:`~.metrics`, :mod:`~.bench` (work–precision tables and the Pareto front),
:mod:`~.stability_map` (observed against predicted critical time steps), :mod:`~.pilot`
(``gmrules run --integrator auto``), :mod:`~.table` (CSV/JSON) and :mod:`~.plots`
(matplotlib, optional) build on it.

The room imports ``run`` and the rooms below it, and never prints: the command line
(``engine/cli/bench.py``, ``engine/cli/sweep.py``) does.
"""
