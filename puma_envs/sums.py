"""Row-wise dot products that give, row by row, the bits of ``ndarray.dot`` on one row.

The single env's cost terms are dot products of (6,) arrays (``e.dot(e)``), which
numpy hands to the BLAS. The BLAS's summation order (and its use of fused
multiply-adds) depends on the library and the CPU: on six numbers, a
left-to-right sum differs from it in the last bit for about 40 % of inputs
(measured on OpenBLAS 0.3.31, Haswell kernel). So the vector env cannot sum
rows its own way and keep the single env's bits. A stacked ``matmul`` of
(N, 1, 6) by (N, 6, 1) runs numpy's vector-dot loop, the same BLAS dot, once
per row, in one call; ``tests/test_vector.py`` checks the bits against
``ndarray.dot`` on the machine that runs the tests.
"""

from __future__ import annotations

import numpy as np


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a[r].dot(b[r])`` for every row r, as shape (N,); a is (N, k), b is (N, k) or (k,) (the same for every row)."""
    if a.ndim != 2 or b.shape not in (a.shape, a.shape[1:]):
        raise ValueError(f"row_dots takes (N, k) and (N, k) or (k,) arrays, got {a.shape} and {b.shape}")
    # (N, 1, k) @ (k, 1), or @ (N, k, 1): one (1, k) x (k, 1) product per row.
    return np.matmul(a[:, None, :], b[..., None])[:, 0, 0]
