"""The compile room: lowered rules to kernels on two back ends, and fused steps.

:mod:`~.kernels` runs a lowered attribute rule (:mod:`gmrules.rules.ir`) on a G-map with
the ``numpy`` reference back end (:mod:`~.backend_numpy`) or generated ``numba`` loops
(:mod:`~.backend_numba`); :mod:`~.fusion` and :mod:`~.fused_step` join the loops of
consecutive kernels into one function, compiled in-process or by :mod:`~.worker`.
"""

from gmrules.engine.compile.kernels import Kernel, KernelError, KernelStats, build_kernel, evaluate

__all__ = ["Kernel", "KernelError", "KernelStats", "build_kernel", "evaluate"]
