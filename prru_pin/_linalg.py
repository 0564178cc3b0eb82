"""Linear-algebra rules shared by the solvers (numpy only)."""

from __future__ import annotations

import numpy as np


def numeric_rank(singular_values: np.ndarray, rtol: float) -> int:
    """The numerical rank of a matrix from its singular values.

    The rule: a singular value counts when it exceeds ``rtol`` times the largest one,
    ``s > rtol * s[0]``; no singular values, or a largest one that is not positive (a zero
    matrix), give rank 0.

    Args:
        singular_values: (k,) the singular values in descending order (``np.linalg.svd``'s);
            the unit of the matrix's entries.
        rtol: the relative threshold (unitless).

    Returns:
        The number of singular values above the threshold, 0 to k.
    """
    s = singular_values
    return int(np.count_nonzero(s > rtol * s[0])) if s.size and s[0] > 0 else 0
