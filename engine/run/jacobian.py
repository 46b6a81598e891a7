"""The linearisation of a step's forces that the implicit and static solvers work on.

A provider, given the vertex positions ``x`` (m) and velocities ``v`` (m/s) of one state, runs
the step's force items there (the kept items before ``integrate``, as the integrators'
``accel`` does) and returns the total force and its two Jacobians as a :class:`StepJacobian`.
Rows and columns are vertex-major: index ``3 i + a`` is component ``a`` (x, y, z) of vertex
``i`` (the G-map's vertex cell index).  Fixed vertices are included; the solvers remove them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # scipy costs ~0.2 s at start-up: explicit scenes never import it
    import scipy.sparse as sp

__all__ = ["JacobianProvider", "StepJacobian"]


@dataclass(frozen=True)
class StepJacobian:
    """The step's forces at one state and their derivatives.

    Attributes:
        force: the total force on each vertex, (N, 3), N.
        dfdx: ∂force/∂pos, CSR (3N, 3N), N/m.
        dfdv: ∂force/∂vel, CSR (3N, 3N), N·s/m.
    """

    force: np.ndarray
    dfdx: sp.csr_matrix
    dfdv: sp.csr_matrix


JacobianProvider = Callable[[np.ndarray, np.ndarray], StepJacobian]
"""``provider(x, v)`` with x, v of shape (N, 3): the :class:`StepJacobian` at that state."""
