"""Small dense linear algebra summed in a fixed order, without BLAS or LAPACK.

A BLAS kernel sums a dot product in an order of its own: numpy's ``@``, ``np.dot``,
``np.linalg.solve``, ``lstsq`` and ``pinv`` give other last bits on a processor whose OpenBLAS
kernel differs (or with another ``OPENBLAS_CORETYPE``). Where the calibration decides on such
numbers (a yaw search between nearly equal scores, an optimiser's comparisons, a gate), other last
bits become other decisions, and a pair's registration centimetres away (docs/design.md). These
functions use numpy's own loops instead (elementwise products, pairwise sums, ``einsum`` without
``optimize``), whose order does not depend on the BLAS kernel, and Gaussian elimination in a
fixed order for the statistics' systems of at most 4 unknowns.
"""
from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``sum(a * b)`` of two 1-D arrays: each product rounded once in the arrays' type, the sum
    numpy's pairwise one in float64."""
    return float(np.multiply(a, b).sum(dtype=np.float64))


def gram(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a.T @ b`` of two tall arrays ``(n, p)`` and ``(n, q)`` -> ``(p, q)``."""
    return np.einsum("ki,kj->ij", a, b)


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of matrices or stacks of them (``(..., m, k)`` and ``(..., k, n)``)."""
    return np.einsum("...ij,...jk->...ik", a, b)


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a small square ``A`` (n x n) and ``b`` (n,) or (n, k): Gaussian elimination
    with partial pivoting (the first largest pivot on a tie). A singular ``A`` gives non-finite
    values, as a zero pivot divides them."""
    A = np.array(A, float)
    x = np.array(b, float)
    vector = x.ndim == 1
    x = x.reshape(len(A), -1)
    n = len(A)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(n):
            p = k + int(np.argmax(np.abs(A[k:, k])))
            if p != k:
                A[[k, p]], x[[k, p]] = A[[p, k]], x[[p, k]]
            f = A[k + 1:, k] / A[k, k]
            A[k + 1:, k:] -= f[:, None] * A[k, k:]
            x[k + 1:] -= f[:, None] * x[k]
        for k in range(n - 1, -1, -1):
            x[k] = (x[k] - (A[k, k + 1:, None] * x[k + 1:]).sum(axis=0)) / A[k, k]
    return x[:, 0] if vector else x


def inverse(A: np.ndarray) -> np.ndarray:
    """``A^-1`` of a small square matrix (:func:`solve` of the identity)."""
    return solve(A, np.eye(len(A)))


def frobenius(A: np.ndarray) -> float:
    """The Frobenius norm of ``A`` (``np.linalg.norm`` of a whole array is a BLAS dot product)."""
    A = np.asarray(A, float)
    return float(np.sqrt((A * A).sum()))
