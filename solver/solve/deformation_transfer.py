"""Deformation transfer (Sumner & Popović 2004), the baseline that transfers the pose, not the shape.

Every triangle of source_rest is made a tetrahedron by a fourth vertex along
its normal scaled by 1/sqrt(length) (Sumner's eq. 1), so the triangle's
deformation to source_pose is one 3×3 matrix Q. The same matrices are applied
to the triangles of target_rest: the result's vertices (and free fourth
vertices) are the least-squares fit  min Σ_j ‖T_j − Q_j‖²_F,  with T_j the
result's deformation of triangle j from target_rest, linear in the unknowns.
The normal equations are factorised once and solved for x, y and z.

Least squares fixes everything but one translation per connected component
(body, eyes, teeth). Each component is placed where source_pose has it, plus
the offset the target has from the source at rest, measured on the root part
(the pelvis) where the component has one: a target that stands beside the
source at rest stands there in the pose too, target_rest == source_rest
reproduces source_pose exactly, and a rest source pose gives target_rest.
"""
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solver.mesh import vertex_adjacency
from solver.sparse_solve import factor_spd
from solver.io.transfer_inputs import TransferInputs


def frame_matrices(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3, 3) per face, columns v2 − v1, v3 − v1 and the fourth vertex's offset n / sqrt(|n|)."""
    T = V[F]
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    n = np.cross(e1, e2)
    n /= np.sqrt(np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300))
    return np.stack([e1, e2, n], axis=2)


def frame_inverses(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3, 3) inverse of every face's frame on V (n, 3); the pseudo-inverse for degenerate faces,
    which the input checks allow (a batched inverse is 4x faster than a batched pinv)."""
    W = frame_matrices(V, F)
    scale = np.einsum("mij,mij->m", W, W) ** 1.5
    regular = np.abs(np.linalg.det(W)) > 1e-9 * scale
    out = np.empty_like(W)
    out[regular] = np.linalg.inv(W[regular])
    out[~regular] = np.linalg.pinv(W[~regular])
    return out


def deformation_gradients(rest: np.ndarray, posed: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3, 3) Q_j mapping each face's frame on ``rest`` (n, 3) to its frame on ``posed`` (n, 3)."""
    return frame_matrices(posed, F) @ frame_inverses(rest, F)


def gradient_operator(rest: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """(3m, n + m) A with (A x)[3j + l] = T_j[c, l], T_j = [x2 − x1, x3 − x1, x4 − x1] W_j⁻¹.

    x holds coordinate c of the n vertices, then of the m fourth vertices;
    W_j is the frame of face j on ``rest`` (n, 3).
    """
    n, m = len(rest), len(F)
    Winv = frame_inverses(rest, F)                             # (m, 3, 3), rows k = edge, cols l
    coef = np.concatenate([-Winv.sum(1, keepdims=True), Winv], axis=1)  # (m, 4, 3): x1, x2, x3, x4
    cols = np.column_stack([F, n + np.arange(m)])              # (m, 4)
    rows = 3 * np.arange(m)[:, None] + np.arange(3)[None, :]   # (m, 3)
    R = np.broadcast_to(rows[:, None, :], (m, 4, 3))
    C = np.broadcast_to(cols[:, :, None], (m, 4, 3))
    return sp.csr_matrix((coef.ravel(), (R.ravel(), C.ravel())), shape=(3 * m, n + m))


def vertex_components(F: np.ndarray, n: int) -> np.ndarray:
    """(n,) connected component of every vertex of faces F (an unreferenced vertex is its own)."""
    return connected_components(vertex_adjacency(F, n), directed=False)[1]


def transfer_gradients(target_rest: np.ndarray, F: np.ndarray, Q: np.ndarray, component: np.ndarray) -> np.ndarray:
    """(n, 3) vertices whose deformation from ``target_rest`` best fits the gradients Q (m, 3, 3).

    Determined up to one translation per connected component (``component`` (n,)):
    the first vertex of each is held at the origin.
    """
    n = len(target_rest)
    A = gradient_operator(target_rest, F)
    anchors = np.unique(component, return_index=True)[1]
    free = np.setdiff1d(np.arange(A.shape[1]), anchors)
    A_free = A[:, free].tocsc()
    solve = factor_spd(A_free.T @ A_free)
    rhs = A_free.T @ Q.transpose(0, 2, 1).reshape(-1, 3)       # column c stacks rows c of every Q_j
    X = np.zeros((A.shape[1], 3))
    X[free] = solve(np.asarray(rhs))
    return X[:n]


def place_components(X: np.ndarray, component: np.ndarray, reference: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(n, 3) X with each connected component (``component`` (n,)) translated onto ``reference`` (n, 3).

    The translation matches the ``weight`` (n,)-weighted centroids of each component.
    """
    total = np.bincount(component, weights=weight)
    shift = np.column_stack([np.bincount(component, weights=weight * (reference - X)[:, c]) for c in range(3)])
    return X + (shift / total[:, None])[component]


def deformation_transfer(inputs: TransferInputs) -> np.ndarray:
    """(n, 3) target_rest deformed the way source_rest deforms into source_pose, placed where source_pose is.

    Input units and vertex order.
    """
    F, seg = inputs.faces, inputs.segmentation
    component = vertex_components(F, len(inputs.target_rest))
    Q = deformation_gradients(inputs.source_rest, inputs.source_pose, F)
    X = transfer_gradients(inputs.target_rest, F, Q, component)
    # Placed by the root part (the pelvis: it stays put while arms and legs move, like a skeleton's
    # root); a component without root vertices (eyes, teeth) by all its vertices.
    root = seg.labels == seg.root
    weight = np.where(np.bincount(component, weights=root)[component] > 0, root, 1.0)
    return place_components(X, component, inputs.source_pose + inputs.target_rest - inputs.source_rest, weight)
