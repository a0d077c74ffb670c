"""The three LAPACK calls the beliefs make at every decision and fit, without scipy.linalg's
wrappers.

From scipy 1.15 each ``scipy.linalg`` call first inspects its arguments for array-API
batching, which costs more than the factorisation itself at the sizes a planner works with
(25 to 300 rows). These call the same LAPACK routines (``potrf``, ``potrs``, ``trtrs``)
directly, so the results are the same bits (``tests/unit/test_gp.py`` checks it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtrs

FloatArray = NDArray[np.float64]


def cholesky_lower(a: FloatArray, *, overwrite: bool = False, clean: bool = True) -> FloatArray:
    """``L`` with ``L L^T = a``; ``clean=False`` leaves the upper triangle undefined (as
    ``scipy.linalg.cho_factor`` does). ``LinAlgError`` unless ``a`` is positive definite."""
    factor, info = dpotrf(a, lower=1, clean=int(clean), overwrite_a=int(overwrite))
    if info != 0:
        raise np.linalg.LinAlgError(f"cholesky failed (LAPACK potrf info {info})")
    return np.asarray(factor)


def cholesky_solve(lower: FloatArray, b: FloatArray) -> FloatArray:
    """``x`` with ``L L^T x = b`` for the lower factor ``L`` of ``cholesky_lower``."""
    x, info = dpotrs(lower, b, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"cholesky solve failed (LAPACK potrs info {info})")
    return np.asarray(x)


def solve_lower(lower: FloatArray, b: FloatArray) -> FloatArray:
    """``x`` with ``L x = b`` for a lower-triangular ``L``."""
    x, info = dtrtrs(lower, b, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular solve failed (LAPACK trtrs info {info})")
    return np.asarray(x)
