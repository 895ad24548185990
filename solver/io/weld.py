"""Vertices split along UV or normal seams, welded for solving and split again for the result.

Exporters store one vertex per position *and* UV (and normal): a seam becomes two rows of vertices at the same
places, and the surface falls apart into islands along it. The solver needs the surface as one piece, so every
input is welded first; the result goes back onto the file's own vertices through the same map.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

# copies of a vertex lie within this share of the bounding box's diagonal (float32 positions of a 2 m body in
# centimetres round at about 1e-7 of it; the closest distinct vertices of a body mesh are about 1e-4 apart)
WELD_TOLERANCE = 1e-6


@dataclass
class Weld:
    """Which welded vertex each file vertex is, and the welded faces."""
    of: np.ndarray      # (n_file,) welded vertex of each file vertex
    first: np.ndarray   # (n,) the lowest file vertex of each welded vertex (welded vertices in its order)
    faces: np.ndarray   # (m, 3) welded faces: the file's, each corner its welded vertex, collapsed faces dropped
    file_faces: np.ndarray  # (m_file, 3) the file's own faces

    @property
    def seams(self) -> int:
        """How many file vertices are copies of another."""
        return len(self.of) - len(self.first)

    def welded(self, X: np.ndarray) -> np.ndarray:
        """(..., n, 3) values of the welded vertices from (..., n_file, 3) values of the file's."""
        return X[..., self.first, :]

    def unwelded(self, X: np.ndarray) -> np.ndarray:
        """(..., n_file, 3) values of the file's vertices from (..., n, 3) values of the welded ones."""
        return X[..., self.of, :]


def weld_seams(V: np.ndarray, F: np.ndarray, tolerance: float = WELD_TOLERANCE) -> Weld:
    """The Weld of (V (n_file, 3), F (m, 3)): vertices within ``tolerance`` of the bounding box's diagonal are
    one (chains of such pairs too), numbered in the order of their first file vertex, so that a file with no
    seam welds to itself."""
    V = np.asarray(V, np.float64)
    n = len(V)
    r = tolerance * float(np.linalg.norm(np.ptp(V, axis=0))) if n else 0.0
    pairs = cKDTree(V).query_pairs(r, output_type="ndarray") if n and r > 0 else np.zeros((0, 2), np.int64)
    if len(pairs) == 0:
        F = np.asarray(F, np.int64)
        return Weld(np.arange(n), np.arange(n), F, F)
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    _, first, inverse = np.unique(comp, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # welded vertices in the order of their first file vertex
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    of = rank[inverse]
    faces = of[np.asarray(F, np.int64)]
    kept = np.flatnonzero((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2]))
    return Weld(of, first[order], faces[kept], np.asarray(F, np.int64))
