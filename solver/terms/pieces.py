"""Rigid pieces: the connected components of a character other than its skin (armour plates, robot shells, a
belt, buttons, eyes) keep their shape exactly.

The iteration moves a piece with the skin it is bridged to (solver.terms.components), and its shape term
lets it bend a little with that skin (1-2 % of its edges' lengths on an armoured body). The last step puts each
piece back to its rest shape in the target, at the rigid motion that fits where the iteration left it best
(least squares, Kabsch): it keeps the piece's place and turn and drops its bending.
"""
import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from solver.io.weld import weld_seams
from solver.mesh import vertex_adjacency

RIGID_TOLERANCE = 1e-9  # of a piece's size: closer to its shape than this, a piece is left as it is
JOINT_WEIGHT = 1e4  # a joint's squared drift in the character's sizes against a piece's mean squared misfit
JOINT_STEPS = 4  # Gauss-Newton steps of place_together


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


def piece_joints(rest: np.ndarray, pieces: tuple[np.ndarray, ...]) -> tuple[tuple[int, int, np.ndarray], ...]:
    """Where the pieces of a character are held together: for each piece and the piece nearest it in ``rest``
    (n, 3), when they are nearer than the larger one's extent (a shell and the ball joint in the cut-back gap
    beside it, two plates that meet; not two far pieces), (i, j, the midpoint (3,) of their closest points).
    Each pair once, i < j, in order."""
    trees = [cKDTree(rest[p]) for p in pieces]
    extent = [float(np.ptp(rest[p], axis=0).max()) for p in pieces]
    joints = {}
    for i, p in enumerate(pieces):
        near = [trees[j].query(rest[p]) if j != i else (np.full(len(p), np.inf), None) for j in range(len(pieces))]
        j = int(np.argmin([d.min() for d, _ in near]))
        d, k = near[j]
        at = int(np.argmin(d))
        if d[at] < max(extent[i], extent[j]) and (min(i, j), max(i, j)) not in joints:
            joints[min(i, j), max(i, j)] = 0.5 * (rest[p[at]] + rest[pieces[j][k[at]]])
    return tuple((i, j, m) for (i, j), m in sorted(joints.items()))


def _cross_matrix(r: np.ndarray) -> np.ndarray:
    """(k, 3, 3): the matrices [r]x with [r]x w = r x w, of r (k, 3)."""
    z = np.zeros(len(r))
    return np.stack([np.stack([z, -r[:, 2], r[:, 1]], 1), np.stack([r[:, 2], z, -r[:, 0]], 1),
                     np.stack([-r[:, 1], r[:, 0], z], 1)], 1)


def place_together(V: np.ndarray, rest: np.ndarray, pieces: tuple[np.ndarray, ...], joints: tuple,
                   steps: int = JOINT_STEPS) -> np.ndarray:
    """(n, 3): place_rigidly, the pieces held at their ``joints`` (piece_joints): the rigid motions of all
    pieces together that best fit each piece's vertices in V (each piece's mean squared distance, so a small
    ball counts as much as a big shell) while every joint's point moves the same with both its pieces
    (JOINT_WEIGHT). Gauss-Newton from each piece's own best fit, ``steps`` times, on the small turn w and shift
    s of every piece about its centroid (x -> x + w x (x - c) + s, 6 unknowns a piece)."""
    if not joints:
        return place_rigidly(V, rest, pieces)
    R, c, c_rest = [], [], []
    for piece in pieces:
        here, there = V[piece], rest[piece]
        c_here, c_there = here.mean(0), there.mean(0)
        R.append(Rotation.align_vectors(here - c_here, there - c_there)[0].as_matrix())
        c.append(c_here)
        c_rest.append(c_there)
    R, c, c_rest = np.array(R), np.array(c), np.array(c_rest)
    at = lambda i, x: (x - c_rest[i]) @ R[i].T + c[i]  # a rest point x (k, 3) placed with piece i
    size = float(np.ptp(rest[np.concatenate(pieces)], axis=0).max())
    for _ in range(steps):
        A = np.zeros((6 * len(pieces), 6 * len(pieces)))
        b = np.zeros(6 * len(pieces))
        for i, piece in enumerate(pieces):  # each piece's own fit: J = [-[r]x, I] over its vertices
            x = at(i, rest[piece])
            J = np.concatenate([-_cross_matrix(x - c[i]), np.broadcast_to(np.eye(3), (len(piece), 3, 3))], 2)
            A[6 * i:6 * i + 6, 6 * i:6 * i + 6] += np.einsum("kai,kaj->ij", J, J) / len(piece)
            b[6 * i:6 * i + 6] += np.einsum("kai,ka->i", J, V[piece] - x) / len(piece)
        for i, j, m in joints:  # the joint's point as piece i places it minus as piece j does, held at 0
            J = np.zeros((3, 6 * len(pieces)))
            xi, xj = at(i, m[None])[0], at(j, m[None])[0]
            J[:, 6 * i:6 * i + 6] = np.hstack([-_cross_matrix((xi - c[i])[None])[0], np.eye(3)])
            J[:, 6 * j:6 * j + 6] = -np.hstack([-_cross_matrix((xj - c[j])[None])[0], np.eye(3)])
            w = JOINT_WEIGHT / size ** 2  # against the pieces' fits, in the units' squared lengths
            A += w * J.T @ J
            b -= w * J.T @ (xi - xj)
        step = np.linalg.solve(A + 1e-12 * np.eye(len(A)), b).reshape(-1, 2, 3)
        R = Rotation.from_rotvec(step[:, 0]).as_matrix() @ R
        c = c + step[:, 1]
    out = V.copy()
    for i, piece in enumerate(pieces):
        placed = at(i, rest[piece])
        # as place_rigidly: a piece already in its shape where it is keeps its exact coordinates
        if np.abs(placed - V[piece]).max() > RIGID_TOLERANCE * np.ptp(rest[piece], axis=0).max():
            out[piece] = placed
    return out
