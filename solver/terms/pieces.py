"""Rigid pieces: the connected components of a character other than its skin (armour plates, robot shells, a
belt, buttons, eyes) keep their shape exactly.

The iteration moves a piece with the skin it is bridged to (solver.terms.components), and its shape term
lets it bend a little with that skin (1-2 % of its edges' lengths on an armoured body). The last step puts each
piece back to its rest shape in the target, at the rigid motion that fits where the iteration left it best
(least squares, Kabsch): it keeps the piece's place and turn and drops its bending.
"""
import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

from solver.io.weld import weld_seams
from solver.mesh import vertex_adjacency

RIGID_TOLERANCE = 1e-9  # of a piece's size: closer to its shape than this, a piece is left as it is


def rigid_pieces(faces: np.ndarray, n: int, labels: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The vertex indices of every edge-connected component of ``faces`` (m, 3) over n vertices but the largest
    (the skin), in the order of their first vertex; vertices on no face are no piece. With ``labels`` (n,) (each
    vertex's part) a largest component that lies in one part is no skin but a piece like the others, as
    solver.io.skin_segmentation.piece_labels reads it: a character made only of pieces (a robot of shells,
    whose largest shell is its head or its hips)."""
    count, comp = connected_components(vertex_adjacency(faces, n), directed=False)
    on_face = np.zeros(n, bool)
    on_face[faces.ravel()] = True
    skin = np.bincount(comp[on_face], minlength=count).argmax()
    if labels is not None and len(np.unique(np.asarray(labels)[(comp == skin) & on_face])) == 1:
        skin = -1
    pieces = [np.flatnonzero((comp == c) & on_face) for c in range(count) if c != skin]
    return tuple(sorted((p for p in pieces if len(p) >= 3), key=lambda p: p[0]))


def place_rigidly(V: np.ndarray, rest: np.ndarray, pieces: tuple[np.ndarray, ...]) -> np.ndarray:
    """(n, 3): V with each piece's vertices replaced by its ``rest`` shape (n, 3) under the rigid motion
    (rotation about its centroid, then translation) that best fits its vertices in V."""
    out = V.copy()
    for piece in pieces:
        here, there = V[piece], rest[piece]
        c_here, c_there = here.mean(0), there.mean(0)
        turn, _ = Rotation.align_vectors(here - c_here, there - c_there)
        placed = turn.apply(there - c_there) + c_here
        # a piece already in its shape keeps its exact coordinates (what does not move is not rounded)
        if np.abs(placed - here).max() > RIGID_TOLERANCE * np.ptp(there, axis=0).max():
            out[piece] = placed
    return out


def mesh_pieces(V: np.ndarray, F: np.ndarray, labels: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """rigid_pieces of a mesh as a file holds it, its UV seams welded first (solver.io.weld: a seam is no piece's
    edge), each piece as the indices of the file's vertices (seam copies included); ``labels``: (k,) the part of
    each of the file's vertices, or None."""
    weld = weld_seams(V, F)
    welded = None if labels is None else np.asarray(labels)[weld.first]
    return tuple(np.flatnonzero(np.isin(weld.of, p)) for p in rigid_pieces(weld.faces, len(weld.first), welded))
