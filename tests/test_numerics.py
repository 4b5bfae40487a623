"""Fixed-order arithmetic (puma_envs.numerics): defined orders, shape independence, accuracy."""

from __future__ import annotations

import functools
import math
import operator
import re
from pathlib import Path

import numpy as np
import pytest

from puma_envs import numerics


def _left_to_right(values: list[float]) -> float:
    """((v0 + v1) + v2) + ... on Python floats: the order numerics.total promises."""
    return functools.reduce(operator.add, values)


@pytest.mark.parametrize("n", [1, 2, 7, 16, 1024])
def test_row_sums_of_a_batch_have_the_bits_of_each_row_alone(n: int) -> None:
    """total, dot and square_dot on (N, k) rows, strided or not, equal the (k,) call and a left-to-right sum."""
    rng = np.random.default_rng(n)
    x = rng.standard_normal((n, 12)) * 10.0 ** rng.uniform(-8.0, 3.0, (n, 1))
    scale = rng.uniform(1e-4, 1.0, 6)
    for view in (x[:, :6], x[:, 6:], np.ascontiguousarray(x[:, 3:9]), x[:, ::2]):
        batch = numerics.dot(view, view)
        shared = numerics.dot(view, scale)
        weighted = numerics.square_dot(view, scale)
        for r, row in enumerate(view):
            expected = _left_to_right((row * row * scale).tolist())
            assert weighted[r] == numerics.square_dot(row, scale) == numerics.dot(row * row, scale) == expected
            assert batch[r] == numerics.dot(row, row) == _left_to_right((row * row).tolist())
            assert shared[r] == numerics.dot(row, scale) == _left_to_right((row * scale).tolist())
            assert numerics.total(view)[r] == _left_to_right(row.tolist())


def test_matrix_products_sum_each_entry_left_to_right() -> None:
    """matvec and matmul give, entry by entry, the left-to-right sum of the products, and agree with @ to rounding."""
    rng = np.random.default_rng(1)
    A, B, x = rng.standard_normal((5, 7)), rng.standard_normal((7, 3)), rng.standard_normal(7)
    product, image = numerics.matmul(A, B), numerics.matvec(A, x)
    for i in range(5):
        assert image[i] == _left_to_right((A[i] * x).tolist())
        for j in range(3):
            assert product[i, j] == _left_to_right((A[i] * B[:, j]).tolist())
    np.testing.assert_allclose(product, A @ B, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(numerics.matmul(A, x), A @ x, rtol=1e-13, atol=1e-14)
    stacked = rng.standard_normal((4, 5, 7))
    np.testing.assert_array_equal(numerics.matvec(stacked, x), [numerics.matvec(m, x) for m in stacked])


def test_solve_inverse_and_pseudo_inverse_match_lapack_to_rounding() -> None:
    """solve, inv, pinv and matrix_power agree with numpy's LAPACK versions to a few ulps on well-posed problems."""
    rng = np.random.default_rng(2)
    A = rng.standard_normal((6, 6)) + 6.0 * np.eye(6)
    B = rng.standard_normal((6, 3))
    np.testing.assert_allclose(numerics.solve(A, B), np.linalg.solve(A, B), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(numerics.solve(A, B[:, 0]), np.linalg.solve(A, B[:, 0]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(numerics.inv(A), np.linalg.inv(A), rtol=1e-12, atol=1e-14)
    # A polynomial basis like PFC's error fit: columns of very different sizes.
    i = np.arange(-19.0, 1.0)
    basis = np.stack([i, i * i, i * i * i], axis=1)
    np.testing.assert_allclose(numerics.pinv(basis), np.linalg.pinv(basis), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(numerics.matrix_power(A / 6.0, 5), np.linalg.matrix_power(A / 6.0, 5), rtol=1e-12)


def test_bad_linear_algebra_input_raises_a_clear_error() -> None:
    """A singular system, a wide or rank-deficient matrix and a negative power raise ValueErrors that say why."""
    with pytest.raises(ValueError, match="singular"):
        numerics.solve(np.zeros((3, 3)), np.ones(3))
    with pytest.raises(ValueError, match=r"A \(n, n\)"):
        numerics.solve(np.ones((2, 3)), np.ones(2))
    with pytest.raises(ValueError, match="tall"):
        numerics.pinv(np.ones((2, 3)))
    with pytest.raises(ValueError, match="dependent"):
        numerics.pinv(np.ones((4, 2)))
    with pytest.raises(ValueError, match="k >= 0"):
        numerics.matrix_power(np.eye(2), -1)


def test_symmetric_eigen_decomposes_and_cholesky_decides_definiteness() -> None:
    """symmetric_eigen rebuilds A = V diag(w) V' with V orthonormal and LAPACK's eigenvalues; definiteness agrees."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        M = rng.standard_normal((4, 4))
        A = M + M.T
        w, V = numerics.symmetric_eigen(A)
        np.testing.assert_allclose(V @ np.diag(w) @ V.T, A, atol=1e-13)
        np.testing.assert_allclose(V.T @ V, np.eye(4), atol=1e-13)
        np.testing.assert_allclose(np.sort(w), np.linalg.eigvalsh(A), atol=1e-13)
        assert numerics.is_positive_definite(A) == bool(np.linalg.eigvalsh(A).min() > 0.0)
        assert numerics.is_positive_definite(M @ M.T + 1e-3 * np.eye(4))


def test_elementary_functions_are_maths_element_by_element() -> None:
    """sin, cos, tanh, exp and log equal math's function on every element, for any shape; powers are products."""
    rng = np.random.default_rng(4)
    x = rng.uniform(-30.0, 30.0, (3, 4, 5))
    for name in ("sin", "cos", "tanh", "exp"):
        ours, theirs = getattr(numerics, name), getattr(math, name)
        np.testing.assert_array_equal(ours(x), np.vectorize(theirs)(x))
        np.testing.assert_array_equal(ours(x[0, 0]), [theirs(v) for v in x[0, 0]])
    np.testing.assert_array_equal(numerics.log(np.abs(x)), np.vectorize(math.log)(np.abs(x)))
    assert numerics.sin(np.float64(0.5)).shape == ()
    np.testing.assert_array_equal(numerics.integer_power(x, 3), x * x * x)
    assert numerics.integer_power(2.0, 10) == 1024.0


def test_bounded_has_the_bits_of_maximum_then_minimum_nan_and_signed_zero_included() -> None:
    """bounded(x, low, high) is minimum(maximum(x, low), high) bit for bit, for one vector and a batch alike."""
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 3.0, (257, 6))
    x[::7, 0], x[::5, 1], x[::3, 2], x[::2, 3] = np.nan, np.inf, -np.inf, -0.0
    x[1::4, 4], x[2::4, 5] = 1.0, -2.0  # on a bound
    high = np.array([1.0, 2.0, 0.5, 1.0, 1.0, 2.0])
    expected = np.minimum(np.maximum(x, -high), high)
    assert numerics.bounded(x, -high, high).tobytes() == expected.tobytes()
    for row, want in zip(x, expected, strict=True):
        assert numerics.bounded(row, -high, high).tobytes() == want.tobytes()


# Calls whose rounding depends on the CPU (BLAS, LAPACK, numpy's SIMD-dispatched functions and reductions).
_CPU_DEPENDENT = re.compile(
    r"[^@]@ |\.dot\(|np\.(linalg|dot|matmul|einsum|inner|sin|cos|tan|tanh|exp|log|log2|log1p|expm1|power|arctan2"
    r"|sum|mean|trace|std|var|prod|cumsum)\b|\.(sum|mean|prod|std|var)\("
)
_OFF_THE_DECIDING_PATH = {
    # System identification from data: an offline tool (scripts/derive_paper_arm.py), never run by an episode.
    "puma_envs/identification.py",
    # PFCGains.closed_loop_poles: a diagnostic for reports, never an input to an action.
    "controllers/pfc.py:        poles = np.linalg.eigvals(self.closed_loop_matrix())",
}


def test_the_env_and_the_laws_call_no_cpu_dependent_arithmetic() -> None:
    """puma_envs and controllers use puma_envs.numerics instead of BLAS, LAPACK and SIMD-dispatched numpy calls."""
    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted([*root.glob("puma_envs/*.py"), *root.glob("controllers/*.py")]):
        name = path.relative_to(root).as_posix()
        if name == "puma_envs/numerics.py" or name in _OFF_THE_DECIDING_PATH:
            continue
        for line in path.read_text().splitlines():
            code = line.split("#", 1)[0]
            if _CPU_DEPENDENT.search(code) and f"{name}:{line}" not in _OFF_THE_DECIDING_PATH:
                found.append(f"{name}: {line.strip()}")
    assert found == [], "use puma_envs.numerics for these:\n" + "\n".join(found)
