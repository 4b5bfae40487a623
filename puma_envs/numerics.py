"""Fixed-order arithmetic: the same bits on every x86-64 CPU, for (k,) and (N, k) arrays alike.

Why this module exists: numpy hands dot products and matrix products to the
BLAS, whose summation order and use of fused multiply-adds depend on the
library's kernel for the CPU (OpenBLAS picks one per CPU model; some hosts
force one with ``OPENBLAS_CORETYPE``), and it dispatches transcendental ufuncs
(``sin``, ``cos``, ``exp``, ``tanh``, ``power``, ...) to different SIMD
implementations by instruction set (AVX-512 or AVX2), each rounding its own
way. A last-bit difference in a torque then grows along a trajectory. Every
number the env, the scenarios and the classical laws decide with is computed
here instead, from operations whose result IEEE 754 fixes:

- element-wise ``+ - * /``, ``sqrt``, ``minimum``/``maximum`` (and :func:`bounded`, the two in one
  call), comparisons (correctly rounded, whatever the SIMD width);
- sums in a fixed order: :func:`total` is ``np.add.accumulate`` along the last
  axis, whose every partial sum is defined as the previous one plus the next
  element, so no library may reorder it, and row r of an (N, k) sum has the
  bits of the (k,) sum of that row;
- elementary functions from Python's :mod:`math` (the C library's, which
  selects one implementation for every CPU with AVX2 and FMA), applied
  element by element.

``docs/reliability.md`` states what this buys, and ``tests/test_numerics.py``
checks the bits of each function under other BLAS kernels and SIMD levels.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

try:
    from numpy._core import umath as _umath
except ImportError:  # numpy 1.x
    from numpy.core import umath as _umath  # type: ignore[no-redef]

# numpy's clip ufunc itself: np.clip wraps it in Python calls that cost more than it does on six joints.
_clip: Callable[..., np.ndarray] = _umath.clip  # type: ignore[attr-defined]

_accumulate = np.add.accumulate
_JOINT_VECTOR = (6,)


def bounded(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``minimum(maximum(x, low), high)`` element by element, in one ufunc call; the same bits (NaN stays NaN).

    Args:
        x: Any shape; ``low`` and ``high`` broadcast against it, with ``low <= high``.
    """
    return _clip(x, low, high)


def total(x: np.ndarray) -> np.ndarray:
    """Sum over the last axis, left to right: ((x0 + x1) + x2) + ...; shape ``x.shape[:-1]``.

    A (k,) array gives a 0-d float64 (use ``float()`` for a Python float).
    """
    return _accumulate(x, axis=-1)[..., -1]


def dot(a: np.ndarray, b: np.ndarray) -> Any:
    """Sum over the last axis of ``a * b``, left to right (broadcasting); shape of the leading axes.

    Two joint vectors (shape (6,) each) give a Python float, computed on Python
    floats in the same order (the env's hot path: a third of the cost, the same
    bits); anything else gives an array (0-d for two vectors).
    """
    if a.shape == b.shape == _JOINT_VECTOR:
        x0, x1, x2, x3, x4, x5 = a.tolist()
        y0, y1, y2, y3, y4, y5 = (x0, x1, x2, x3, x4, x5) if a is b else b.tolist()
        return x0 * y0 + x1 * y1 + x2 * y2 + x3 * y3 + x4 * y4 + x5 * y5
    return _accumulate(a * b, axis=-1)[..., -1]


def square_dot(a: np.ndarray, w: np.ndarray) -> Any:
    """Sum over the last axis of ``(a * a) * w``, left to right: :func:`dot` of ``a * a`` with ``w``, the same bits.

    Two joint vectors give a Python float, squared on Python floats (one numpy operation fewer on the hot path).
    """
    if a.shape == w.shape == _JOINT_VECTOR:
        x0, x1, x2, x3, x4, x5 = a.tolist()
        y0, y1, y2, y3, y4, y5 = w.tolist()
        return x0 * x0 * y0 + x1 * x1 * y1 + x2 * x2 * y2 + x3 * x3 * y3 + x4 * x4 * y4 + x5 * x5 * y5
    return _accumulate(a * a * w, axis=-1)[..., -1]


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` in fixed order: A (..., m, k), x (..., k) -> (..., m), each entry a left-to-right sum."""
    return _accumulate(A * x[..., None, :], axis=-1)[..., -1]


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` in fixed order for 2-D arrays: (m, k) @ (k, n) -> (m, n), or (m, k) @ (k,) -> (m,)."""
    if B.ndim == 1:
        return matvec(A, B)
    # (m, 1, k) * (1, n, k): entry (i, j) sums A[i, :] * B[:, j] left to right.
    return _accumulate(A[:, None, :] * B.T[None, :, :], axis=-1)[..., -1]


def norm(x: np.ndarray) -> float:
    """Euclidean norm of a vector, sqrt of its fixed-order sum of squares."""
    return math.sqrt(float(dot(x, x)))


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The solution X of A X = B by Gaussian elimination with partial pivoting, in a fixed order.

    For the small systems of controller design (n up to a few dozen); LAPACK's
    blocked kernels differ by CPU.

    Args:
        A: (n, n), non-singular.
        B: (n,) or (n, m).

    Raises:
        ValueError: If A is not square, the shapes do not match, or A is singular.
    """
    A = np.array(A, dtype=float)
    X = np.array(B, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n) or X.shape[0] != n:
        raise ValueError(f"solve needs A (n, n) and B (n,) or (n, m), got {A.shape} and {X.shape}")
    vector = X.ndim == 1
    if vector:
        X = X[:, None]
    for col in range(n):
        pivot = col + int(np.argmax(np.abs(A[col:, col])))
        if A[pivot, col] == 0.0:
            raise ValueError("solve: the matrix is singular")
        if pivot != col:
            A[[col, pivot]] = A[[pivot, col]]
            X[[col, pivot]] = X[[pivot, col]]
        factors = A[col + 1 :, col] / A[col, col]
        A[col + 1 :, col:] -= factors[:, None] * A[col, col:]
        X[col + 1 :] -= factors[:, None] * X[col]
    for row in range(n - 1, -1, -1):
        # Back substitution: X[row] = (X[row] - sum_j>row A[row, j] X[j]) / A[row, row], the sum left to right.
        if row < n - 1:
            X[row] = X[row] - dot(X[row + 1 :].T, A[row, row + 1 :])
        X[row] = X[row] / A[row, row]
    return X[:, 0] if vector else X


def inv(A: np.ndarray) -> np.ndarray:
    """The inverse of a small non-singular square matrix, by :func:`solve`."""
    return solve(A, np.eye(A.shape[0]))


def pinv(A: np.ndarray) -> np.ndarray:
    """The Moore-Penrose pseudo-inverse of a tall (m, n) matrix of full column rank, shape (n, m).

    By modified Gram-Schmidt on the columns scaled to unit norm (the scaling
    keeps polynomial bases of very different magnitudes well conditioned),
    A = Q R, pinv(A) = R^-1 Q'. Every sum is in a fixed order.

    Raises:
        ValueError: If A is wider than tall or its columns are linearly dependent.
    """
    A = np.array(A, dtype=float)
    m, n = A.shape
    if m < n:
        raise ValueError(f"pinv needs a tall matrix (m >= n), got {A.shape}")
    scale = np.array([norm(A[:, j]) for j in range(n)])
    if not np.all(scale > 0.0):
        raise ValueError("pinv: a column is zero")
    Q = A / scale
    R = np.zeros((n, n))
    for j in range(n):
        for i in range(j):
            R[i, j] = float(dot(Q[:, i], Q[:, j]))
            Q[:, j] = Q[:, j] - R[i, j] * Q[:, i]
        R[j, j] = norm(Q[:, j])
        if R[j, j] <= 1e-12:
            raise ValueError("pinv: the columns are linearly dependent")
        Q[:, j] = Q[:, j] / R[j, j]
    # A = Q R diag(scale), so pinv(A) = diag(1/scale) R^-1 Q'.
    return solve(R, Q.T) / scale[:, None]


def matrix_power(A: np.ndarray, k: int) -> np.ndarray:
    """A^k for a square matrix and an integer k >= 0, by repeated :func:`matmul` (A A ... A, left to right)."""
    if k < 0:
        raise ValueError(f"matrix_power needs k >= 0, got {k}")
    out = np.eye(A.shape[0])
    for _ in range(k):
        out = matmul(out, A)
    return out


def elementwise(function: Callable[[float], float]) -> Callable[[np.ndarray], np.ndarray]:
    """``function`` of :mod:`math`, applied element by element to an array (any shape), as float64."""

    def apply(x: np.ndarray) -> np.ndarray:
        if type(x) is np.ndarray and x.ndim == 1:
            # The hot path (a joint vector per control period), without the reshaping.
            return np.array(list(map(function, x.tolist())), dtype=float)
        x = np.asarray(x, dtype=float)
        return np.array(list(map(function, x.ravel().tolist())), dtype=float).reshape(x.shape)

    apply.__name__ = function.__name__
    apply.__doc__ = f"math.{function.__name__}, element by element (same bits on every CPU with AVX2 and FMA)."
    return apply


sin = elementwise(math.sin)
cos = elementwise(math.cos)
tanh = elementwise(math.tanh)
exp = elementwise(math.exp)
log = elementwise(math.log)


def integer_power(x: np.ndarray | float, k: int) -> np.ndarray | float:
    """x^k for an integer k >= 0 as the product x x ... x, left to right (k = 0 gives ones)."""
    if k < 0:
        raise ValueError(f"integer_power needs k >= 0, got {k}")
    out = np.ones_like(x, dtype=float) if isinstance(x, np.ndarray) else 1.0
    for _ in range(k):
        out = out * x
    return out


def is_positive_definite(A: np.ndarray) -> bool:
    """Whether a symmetric matrix is positive definite: a Cholesky factorization, in a fixed order, succeeds."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        pivot = A[j, j] - float(dot(L[j, :j], L[j, :j])) if j else A[j, j]
        if not pivot > 0.0:  # also False for NaN
            return False
        L[j, j] = math.sqrt(pivot)
        for i in range(j + 1, n):
            L[i, j] = ((A[i, j] - float(dot(L[i, :j], L[j, :j]))) if j else A[i, j]) / L[j, j]
    return True


def symmetric_eigen(A: np.ndarray, sweeps: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues w and orthonormal eigenvectors V (columns) of a small symmetric matrix, A = V diag(w) V'.

    Cyclic Jacobi rotations in a fixed order (LAPACK's ``syevd`` rounds by CPU);
    accurate to a few ulps of the largest eigenvalue, for matrices of a few rows.
    """
    A = np.array(A, dtype=float)
    n = A.shape[0]
    V = np.eye(n)
    for _ in range(sweeps):
        off = float(total(total(np.triu(A, 1) * np.triu(A, 1))))
        if off <= 1e-300 or off <= (1e-32 * float(total(total(A * A)))):
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if A[p, q] == 0.0:
                    continue
                # The rotation that zeroes A[p, q] (Golub & Van Loan, Algorithm 8.5.1).
                theta = (A[q, q] - A[p, p]) / (2.0 * A[p, q])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                rows_p, rows_q = A[p].copy(), A[q].copy()
                A[p], A[q] = c * rows_p - s * rows_q, s * rows_p + c * rows_q
                cols_p, cols_q = A[:, p].copy(), A[:, q].copy()
                A[:, p], A[:, q] = c * cols_p - s * cols_q, s * cols_p + c * cols_q
                vp, vq = V[:, p].copy(), V[:, q].copy()
                V[:, p], V[:, q] = c * vp - s * vq, s * vp + c * vq
    return np.diag(A).copy(), V


# -- the numeric setup ---------------------------------------------------------------------------

NUMPY_AVX512_FEATURES = (
    "AVX512F AVX512CD AVX512VL AVX512BW AVX512DQ AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR X86_V4"
)
"""``NPY_DISABLE_CPU_FEATURES`` value that turns numpy's AVX-512 loops off (what a CPU without AVX-512 runs)."""

CPU_CONFIGURATIONS: dict[str, dict[str, str]] = {
    "openblas-haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "numpy-no-avx512": {"NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512_FEATURES},
    "mkl-avx2": {"MKL_CBWR": "AVX2"},
    "all-three": {
        "OPENBLAS_CORETYPE": "Haswell",
        "NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512_FEATURES,
        "MKL_CBWR": "AVX2",
    },
}
"""Environment settings that move numpy, OpenBLAS and torch's MKL onto another CPU's code paths on
this machine (set before the process starts); the env, the classical laws and the shipped models give
the same bits under each and under none (``tests/test_cpu_configurations.py``)."""


def cpu_flags() -> frozenset[str]:
    """The instruction-set flags the CPU reports (``avx2``, ``fma``, ``avx512f``, ...; Linux's /proc/cpuinfo).

    These are the hardware's, whatever numpy was told to use; empty where the file is missing.
    """
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def numpy_simd() -> str:
    """numpy's dispatch levels in use (``X86_V3``: AVX2 and FMA; ``X86_V4``: AVX-512), space-separated."""
    from numpy._core._multiarray_umath import __cpu_features__

    return " ".join(name for name in ("X86_V3", "X86_V4") if __cpu_features__.get(name))


def blas_core() -> str:
    """The kernel family numpy's OpenBLAS runs on this CPU (e.g. ``Haswell``, ``SkylakeX``), or "unknown"."""
    import ctypes
    import glob
    import os

    here = os.path.dirname(np.__file__)
    for path in glob.glob(os.path.join(here, "..", "numpy.libs", "*openblas*")):
        lib = ctypes.CDLL(path)
        for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            function = getattr(lib, symbol, None)
            if function is not None:
                function.restype = ctypes.c_char_p
                return str(function().decode())
    return "unknown"


def numeric_setup() -> dict[str, str]:
    """What decides the last bits of numpy's and the C library's arithmetic here, for manifests and reports."""
    import os
    import platform

    flags = cpu_flags()
    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    libc, libc_version = platform.libc_ver()
    return {
        "cpu": " ".join(name for name in ("avx2", "fma", "avx512f") if name in flags),
        "numpy": np.__version__,
        "numpy_simd": numpy_simd(),
        "blas": f"{blas.get('name', '?')} {blas.get('version', '?')} ({blas_core()})",
        "libc": f"{libc} {libc_version}".strip(),
        "env": " ".join(
            f"{key}={os.environ[key]}"
            for key in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "MKL_CBWR")
            if key in os.environ
        ),
    }
