"""Factorisation of the symmetric positive definite systems of the solver (ARAP, deformation transfer, fitting)."""
import numba
import numpy as np
import pymetis
import scipy.sparse as sp
from numba import float64, int32, int64
from scipy.sparse.linalg import splu


def nested_dissection(A: sp.spmatrix) -> np.ndarray:
    """(n,) METIS's nested-dissection ordering of the graph of the symmetric (n, n) A's off-diagonal entries."""
    G = sp.csr_matrix(A)
    G = (G - sp.diags(G.diagonal())).tocsr()
    G.eliminate_zeros()
    order, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(G.indptr, G.indices))  # and its inverse
    return np.asarray(order, np.int64)


def superlu_spd(A: sp.spmatrix, order: np.ndarray | None = None):
    """SuperLU's factors of the SPD (n, n) sparse A ordered by ``order`` (None: nested_dissection(A)), with no
    pivoting (safe for SPD), and the order: (scipy SuperLU, order (n,))."""
    order = nested_dissection(A) if order is None else order
    return splu(sp.csc_matrix(A)[order][:, order].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True}), order


def factor_spd(A: sp.spmatrix, order: np.ndarray | None = None):
    """Solve function of the SPD (n, n) sparse A, taking (n,) or (n, c) right-hand sides. order: (n,) a
    nested_dissection of A's pattern or of one that holds it, for a sequence of systems of one pattern
    (a fit's steps: the ordering costs as much as SuperLU's factorisation of a 13.7k-vertex body).

    SuperLU factorises A ordered by nested dissection (METIS): a mesh's Laplacian splits along small
    separators, and against SuperLU's own minimum-degree ordering of A + Aᵀ the factors are sparser (the
    ARAP system's, at 110k vertices, factor in 1.4 s instead of 11 s). Unpivoted, the factorisation of the
    symmetric A is A = L D Lᵀ (SuperLU's U is D Lᵀ), and the solves substitute through L alone
    (``_substitute``): they read half the factor that SuperLU's own solve reads, all right-hand sides at
    once, and solve the 51 columns of a volume refresh in a quarter of its time, the 3 columns of a step (x,
    y, z: ``_substitute_xyz``, in registers) in half.
    """
    lu, order = superlu_spd(A, order)
    L = lu.L  # (CSC, its unit diagonal among the entries: the substitution skips it)
    L.sort_indices()
    factor = (L.indptr.astype(np.int32, copy=False), L.indices.astype(np.int32, copy=False),
              L.data.astype(np.float64, copy=False), np.ascontiguousarray(lu.U.diagonal(), dtype=np.float64), order)

    def solve(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=np.float64)
        B = np.ascontiguousarray(b.reshape(len(b), -1))
        return (_substitute_xyz if B.shape[1] == 3 else _substitute)(*factor, B).reshape(b.shape)

    return solve


_FACTOR = (int32[::1], int32[::1], float64[::1], float64[::1], int64[::1], float64[:, ::1])


@numba.njit(_FACTOR, cache=True)
def _substitute(indptr, indices, data, diagonal, order, B):
    """(n, k) x = Pᵀ L⁻ᵀ D⁻¹ L⁻¹ P b for the right-hand sides B (n, k): L unit lower triangular by columns
    (indptr, indices, data; the diagonal's entries are skipped), D its (n,) diagonal, P the rows in ``order``."""
    n, k = B.shape
    X = np.empty((n, k))
    for r in range(n):
        X[r] = B[order[r]]
    for j in range(n):  # L y = P b, column by column: each solved entry updates the rows below it
        for p in range(indptr[j], indptr[j + 1]):
            i, lij = indices[p], data[p]
            if i == j:
                continue
            for c in range(k):
                X[i, c] -= lij * X[j, c]
    for j in range(n - 1, -1, -1):  # D Lᵀ x = y, row j of Lᵀ being column j of L
        scale = 1.0 / diagonal[j]
        for c in range(k):
            X[j, c] *= scale
        for p in range(indptr[j], indptr[j + 1]):
            i, lij = indices[p], data[p]
            if i == j:
                continue
            for c in range(k):
                X[j, c] -= lij * X[i, c]
    out = np.empty((n, k))
    for r in range(n):
        out[order[r]] = X[r]
    return out


@numba.njit(_FACTOR, cache=True)
def _substitute_xyz(indptr, indices, data, diagonal, order, B):
    """_substitute of three right-hand sides B (n, 3), the entry of the solved row held in registers (the
    compiler cannot tell it from the rows it updates): half the time of the loop over k columns."""
    n = len(B)
    X = np.empty((n, 3))
    for r in range(n):
        X[r, 0], X[r, 1], X[r, 2] = B[order[r], 0], B[order[r], 1], B[order[r], 2]
    for j in range(n):
        x0, x1, x2 = X[j, 0], X[j, 1], X[j, 2]
        for p in range(indptr[j], indptr[j + 1]):
            i, lij = indices[p], data[p]
            if i == j:
                continue
            X[i, 0] -= lij * x0
            X[i, 1] -= lij * x1
            X[i, 2] -= lij * x2
    for j in range(n - 1, -1, -1):
        scale = 1.0 / diagonal[j]
        x0, x1, x2 = X[j, 0] * scale, X[j, 1] * scale, X[j, 2] * scale
        for p in range(indptr[j], indptr[j + 1]):
            i, lij = indices[p], data[p]
            if i == j:
                continue
            x0 -= lij * X[i, 0]
            x1 -= lij * X[i, 1]
            x2 -= lij * X[i, 2]
        X[j, 0], X[j, 1], X[j, 2] = x0, x1, x2
    out = np.empty((n, 3))
    for r in range(n):
        out[order[r], 0], out[order[r], 1], out[order[r], 2] = X[r, 0], X[r, 1], X[r, 2]
    return out
