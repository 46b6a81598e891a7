"""Numerical kernels on plain numpy arrays: materials, element formulas, integrators and
stability estimates.  Nothing here knows about G-maps or the rule language.

Example:
    >>> import numpy as np
    >>> from gmrules.physics import eval_springs
    >>> x = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    >>> f = eval_springs(x, np.zeros_like(x), np.array([0]), np.array([1]),
    ...                  k=10.0, l0=1.0, kd=0.0)
    >>> f[0].tolist()   # the stretched spring pulls vertex 0 towards vertex 1 (N)
    [10.0, 0.0, 0.0]
"""

from gmrules.physics import integrators, mass, materials, solvers, springs, stability
from gmrules.physics.integrators import *  # noqa: F403 - the module's __all__ is the API
from gmrules.physics.mass import *  # noqa: F403
from gmrules.physics.materials import *  # noqa: F403
from gmrules.physics.solvers import *  # noqa: F403
from gmrules.physics.springs import *  # noqa: F403
from gmrules.physics.stability import *  # noqa: F403

__all__ = [
    *integrators.__all__,
    *mass.__all__,
    *materials.__all__,
    *solvers.__all__,
    *springs.__all__,
    *stability.__all__,
]
