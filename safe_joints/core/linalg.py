"""Small dense linear algebra for compiled kernels: copies and solves without allocation or BLAS.

The systems are the controlled joints' (n <= ~10): a hand-written elimination is faster than a LAPACK
call from numba at that size and allocates nothing inside the substep loop.
"""

from __future__ import annotations

from .jit import kernel

__all__ = ["copy_into", "principal_block", "solve_in_place", "solve_small"]


@kernel(inline="always")
def copy_into(dst, src):
    """``dst[:] = src`` for 1-D arrays of one length, as a loop. Kernels use it instead of a slice
    assignment, for which numba compiles a formatted shape-mismatch error: about 3 s of compilation
    per process and array rank (numba 0.68), paid by every process that steps a wrapped env."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@kernel
def solve_in_place(A, x):
    """Solve ``A y = x`` (``(n, n)``, ``n`` small) by Gaussian elimination with partial pivoting, writing
    ``y`` into ``x`` and the elimination into ``A`` (no allocation); False if ``A`` is singular."""
    n = x.shape[0]
    for k in range(n):
        p, best = k, abs(A[k, k])
        if best == best:  # the pivot is the column's first largest entry, or its first NaN (as numpy's argmax)
            for row in range(k + 1, n):
                v = abs(A[row, k])
                if not v <= best:
                    p, best = row, v
                    if v != v:
                        break
        if best < 1e-12:  # (False for NaN: a NaN system gives NaN, which the callers' finiteness checks see)
            return False
        if p != k:
            for col in range(n):
                A[k, col], A[p, col] = A[p, col], A[k, col]
            x[k], x[p] = x[p], x[k]
        for row in range(k + 1, n):
            f = A[row, k] / A[k, k]
            for col in range(k, n):
                A[row, col] -= f * A[k, col]
            x[row] -= f * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for col in range(k + 1, n):
            acc -= A[k, col] * x[col]
        x[k] = acc / A[k, k]
    return True


@kernel
def solve_small(S, r):
    """Solve ``S x = r`` (``n`` small; :func:`solve_in_place` on copies); None if singular."""
    x = r.copy()
    return x if solve_in_place(S.copy(), x) else None


@kernel(inline="always")
def principal_block(out, matrix, diagonal, index):
    """``out`` = the principal block of ``matrix + diag(diagonal)`` on the rows and columns ``index``
    (``(k,)`` int; ``out`` ``(k, k)``, ``matrix`` ``(n, n)``, ``diagonal`` ``(n,)``)."""
    for i in range(index.shape[0]):
        for j in range(index.shape[0]):
            out[i, j] = matrix[index[i], index[j]]
        out[i, i] += diagonal[index[i]]
