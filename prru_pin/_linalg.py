"""Linear-algebra rules shared by every tier (numpy only)."""

from __future__ import annotations

import numpy as np


def numeric_rank(singular_values: np.ndarray, rtol: float) -> int:
    """Numerical rank: the singular values above ``rtol`` times the largest.

    The package's one rank rule (closure Jacobians, identification Jacobians, minimal models):
    a singular value counts when ``s > rtol * s[0]``; an empty or zero matrix has rank 0.

    Args:
        singular_values: (k,) singular values in non-increasing order (``s[0]`` the largest).
        rtol: relative threshold (dimensionless).

    Returns:
        The number of singular values above the threshold.
    """
    s = singular_values
    return int(np.count_nonzero(s > rtol * s[0])) if s.size and s[0] > 0 else 0
