"""Factorisation of the symmetric positive definite systems of the solver (ARAP, deformation transfer, fitting)."""
import numpy as np
import pymetis
import scipy.sparse as sp
from scipy.sparse.linalg import splu


def nested_dissection(A: sp.spmatrix) -> np.ndarray:
    """(n,) METIS's nested-dissection ordering of the graph of the symmetric (n, n) A's off-diagonal entries."""
    G = sp.csr_matrix(A)
    G = (G - sp.diags(G.diagonal())).tocsr()
    G.eliminate_zeros()
    order, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(G.indptr, G.indices))  # and its inverse
    return np.asarray(order, np.int64)


def factor_spd(A: sp.spmatrix, order: np.ndarray | None = None):
    """Solve function of the SPD (n, n) sparse A, taking (n,) or (n, c) right-hand sides. order: (n,) a
    nested_dissection of A's pattern or of one that holds it, for a sequence of systems of one pattern
    (a fit's steps: the ordering costs as much as SuperLU's factorisation of a 13.7k-vertex body).

    SuperLU with no pivoting (safe for SPD) on A ordered by nested dissection (METIS): a mesh's Laplacian
    splits along small separators, and against SuperLU's own minimum-degree ordering of A + Aᵀ the
    factors of the ARAP system solve the 51 columns of a volume refresh in half the time at 13.7k and
    55k vertices, and at 110k factor in 1.4 s instead of 11 s and solve in a quarter of the time.
    """
    order = nested_dissection(A) if order is None else order
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    lu = splu(sp.csc_matrix(A)[order][:, order].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    return lambda b: lu.solve(np.asarray(b)[order])[inverse]
