"""A small dense linear program: ``max c.x`` over ``A x <= b``, ``0 <= x <= upper``, with ``b >= 0``.

What :func:`safe_joints.estimate_impact_margin` solves for the per-joint velocity scales (a handful of
variables, at most a few thousand rows); numpy only, so that the bounds math stays free of SciPy.
``b >= 0`` makes ``x = 0`` a vertex, so the simplex method starts there without a first phase; Bland's
rule (the lowest index enters and leaves) rules out cycling on the degenerate vertices such problems have.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .errors import ParameterError

__all__ = ["maximize"]

_TOLERANCE = 1e-12  # reduced costs and pivots below this count as zero (the data are O(1))


def maximize(c: npt.ArrayLike, A: npt.ArrayLike, b: npt.ArrayLike, upper: npt.ArrayLike) -> np.ndarray:
    """The ``x`` ``(n,)`` maximising ``c @ x`` subject to ``A @ x <= b`` (``A`` ``(m, n)``, ``b`` ``(m,)``
    non-negative) and ``0 <= x <= upper`` (``(n,)``, non-negative, finite); every input finite.

    Raises :class:`~safe_joints.ParameterError` for wrong shapes, non-finite entries, a negative ``b`` or
    ``upper``. The problem is bounded by ``upper``, so an optimum always exists; the result is feasible
    to rounding (the callers check it with their own tolerance)."""
    c, A, b, upper = (np.asarray(v, dtype=float) for v in (c, A, b, upper))
    n = c.shape[0] if c.ndim == 1 else -1
    if c.ndim != 1 or A.ndim != 2 or A.shape[1] != n or b.shape != (A.shape[0],) or upper.shape != (n,):
        raise ParameterError(f"maximize must get c (n,), A (m, n), b (m,) and upper (n,). Got: c {c.shape}, "
                             f"A {A.shape}, b {b.shape}, upper {upper.shape}")
    if not all(np.isfinite(v).all() for v in (c, A, b, upper)):
        raise ParameterError("maximize must get finite c, A, b and upper. Got: a NaN or infinite entry")
    if (b < 0).any() or (upper < 0).any():
        raise ParameterError(f"maximize must get b >= 0 and upper >= 0 (x = 0 feasible). Got: min b {b.min():.4g}, "
                             f"min upper {upper.min():.4g}")
    rows = np.vstack([A, np.eye(n)])  # the upper bounds as rows of their own
    rhs = np.concatenate([b, upper])
    m = rows.shape[0]
    # tableau [rows | I | rhs] with the objective row last: -c for the decision variables
    tableau = np.zeros((m + 1, n + m + 1))
    tableau[:m, :n], tableau[:m, n:n + m], tableau[:m, -1] = rows, np.eye(m), rhs
    tableau[m, :n] = -c
    basis = list(range(n, n + m))
    for _ in range(50 * (n + m)):  # Bland's rule terminates; the cap only guards against rounding loops
        entering = next((j for j in range(n + m) if tableau[m, j] < -_TOLERANCE), None)
        if entering is None:
            break
        column = tableau[:m, entering]
        ratios = np.full(m, np.inf)
        positive = column > _TOLERANCE
        ratios[positive] = tableau[:m, -1][positive] / column[positive]
        best = ratios.min()
        if not np.isfinite(best):  # (no positive pivot: cannot happen with the upper-bound rows but to rounding)
            break
        leaving = min((i for i in range(m) if ratios[i] <= best + _TOLERANCE), key=lambda i: basis[i])
        tableau[leaving] /= tableau[leaving, entering]
        for i in range(m + 1):
            if i != leaving and tableau[i, entering] != 0.0:
                tableau[i] -= tableau[i, entering] * tableau[leaving]
        basis[leaving] = entering
    x = np.zeros(n + m)
    for i, j in enumerate(basis):
        x[j] = tableau[i, -1]
    return np.clip(x[:n], 0.0, upper)
