"""Bridges that tie a template's loose components (eyes, teeth) to its body.

A connected component that shares no edge with the body has nothing in a
shape term that moves it with the body: the body reshapes around it and it
stays behind (eyes left above a head that got shorter). Bridge edges from
each vertex of a loose component to its nearest body vertices make it part of
the local shape the terms preserve.
"""
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

BRIDGES_PER_VERTEX = 3


def component_bridges(V: np.ndarray, F: np.ndarray, k: int = BRIDGES_PER_VERTEX) -> np.ndarray:
    """(b, 2) edges (loose vertex, nearest body vertex): k per vertex of every component but the largest.

    V (n, 3) a reference shape of the template (its rest pose), F (m, 3) faces.
    Vertices that no face uses count as components of their own.
    """
    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    graph = coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    body = comp == np.argmax(np.bincount(comp))
    loose = np.flatnonzero(~body)
    if len(loose) == 0:
        return np.zeros((0, 2), np.int64)
    body_index = np.flatnonzero(body)
    extra = min(k + 4, len(body_index))
    dist, nearest = cKDTree(V[body_index]).query(V[loose], k=extra)
    dist, nearest = np.asarray(dist).reshape(len(loose), extra), np.asarray(nearest).reshape(len(loose), extra)
    # Equal distances (a symmetric template) go to the smaller index, so round-off in a rotated
    # copy of the mesh cannot pick other bridges.
    scale = float(np.ptp(V, axis=0).max()) or 1.0
    order = np.lexsort((nearest, np.round(dist / (1e-9 * scale))), axis=1)[:, :k]
    chosen = np.take_along_axis(nearest, order, axis=1)
    return np.column_stack([np.repeat(loose, k), body_index[chosen.ravel()]]).astype(np.int64)
