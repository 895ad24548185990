"""Mesh primitives every layer shares: the edge graph, vertex normals and edge lengths of a triangle mesh."""
import igl
import numpy as np
import scipy.sparse as sp


def vertex_adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) symmetric 0/1 matrix of the mesh edges of faces F (m, 3); unreferenced trailing vertices
    get empty rows."""
    A = igl.adjacency_matrix(F).tocsr().astype(np.float64)
    A.resize((n, n))
    A.data[:] = 1.0
    return A


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals."""
    return igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)


def edge_lengths(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(e,) length of each unique undirected edge of F, in a fixed order."""
    E = igl.edges(F)
    return np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
