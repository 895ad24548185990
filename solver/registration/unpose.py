"""A target in another rest pose than the source's (a T-pose against an A-pose, two T-poses whose spines differ):
the template fitted to it is turned back to the source's rest pose along the part tree, so that the transfer
takes the target's shape and not its pose.

The fit (solver.registration.template_fit) follows the target's surface whatever its pose; its parts then sit turned
from the source's rest (part_turns: an arm raised from an A- to a T-pose, 45°). Each part's turn relative to its
parent (best-fit rotations, solver.segmentation.part_motions) is undone about the part's joint (its seam with its
parent, solver.segmentation.joints), composed down the tree so that a limb keeps its length and place; the
vertices blend the parts' motions by soft part weights (the one-hot labels diffused a few rings across each
seam), as linear blend skinning does, so the shoulder bends instead of tearing. The result on the template
is carried onto the target's own vertices from the fit in the target's pose (the carry follows the template's
surface whatever its pose), so nothing of the un-posing reaches the delivered mesh but the pose itself.
"""
import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from solver.segmentation import Segmentation, joints, part_geometry, part_motions
from solver.sparse_solve import factor_spd
from solver.mesh import vertex_adjacency

LEAST_TURN_DEG = 5.0  # the turns a fit in the source's own rest pose shows (docs/method.md): not undone
# (I + s L) W = labels, L the uniform graph Laplacian: the blend across a seam spreads over about sqrt(s) rings
SEAM_DIFFUSION = 10.0


def soft_part_weights(faces: np.ndarray, labels: np.ndarray, n_parts: int, diffusion: float = SEAM_DIFFUSION
                      ) -> np.ndarray:
    """(n, k) weights of each vertex in each part: the one-hot labels (n,) diffused across the seams, rows
    summing to 1."""
    n = len(labels)
    A = vertex_adjacency(faces, n)
    L = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    W = factor_spd((sp.eye(n) + diffusion * L).tocsc())(np.eye(n_parts)[labels])
    W = np.clip(W, 0.0, None)
    return W / W.sum(axis=1, keepdims=True)


def limb_rotations(source_rest: np.ndarray, fitted: np.ndarray, faces: np.ndarray, seg: Segmentation
                   ) -> np.ndarray:
    """(k, 3, 3) each part's rotation from ``source_rest`` to ``fitted`` (both (n, 3)): a limb segment's (a part
    with one child) the least rotation that turns its bone, from its joint to its child's, onto the fitted one
    (a best fit of its skin underrates a raised arm, whose shoulder the fit shears: 31 of 45 degrees on a
    T-pose); any other part's the best fit of its vertices (Kabsch, solver.segmentation.part_motions)."""
    R, _ = part_motions(source_rest, fitted, seg.labels, seg.n_parts)
    before = joints(source_rest, seg, part_geometry(faces, seg, source_rest))
    after = joints(fitted, seg, part_geometry(faces, seg, fitted))
    for p in range(seg.n_parts):
        children = np.flatnonzero(seg.parent == p)
        if len(children) == 1:
            c = children[0]
            turn, _ = Rotation.align_vectors(after[c] - after[p], before[c] - before[p])
            R[p] = turn.as_matrix()
    return R


def part_unposing(fitted: np.ndarray, source_rest: np.ndarray, faces: np.ndarray, seg: Segmentation,
                  least_deg: float = LEAST_TURN_DEG) -> tuple[np.ndarray, np.ndarray]:
    """(M (k, 3, 3), t (k, 3)): each part's motion x -> M x + t that undoes its turn from ``source_rest`` relative
    to its parent in the fitted template ``fitted`` (n, 3), about its joint, down the part tree (the root keeps
    its place and turn); turns under ``least_deg`` are kept."""
    R = limb_rotations(source_rest, fitted, faces, seg)
    centre = joints(fitted, seg, part_geometry(faces, seg, fitted))
    M, t = np.tile(np.eye(3), (seg.n_parts, 1, 1)), np.zeros((seg.n_parts, 3))
    for p in seg.order():  # parents first: each part's motion is its own turn undone, then its parent's motion
        q = seg.parent[p]
        if q < 0:
            continue
        undo = R[q] @ R[p].T  # turns the part from its fitted orientation R_p to its parent's R_q
        if np.degrees(Rotation.from_matrix(undo).magnitude()) < least_deg:
            undo = np.eye(3)  # a few degrees are the fit's, not a pose (fingers, a shoulder's skin): kept
        # x -> M_q (c + undo (x - c)) + t_q, c the part's joint where the fit put it
        M[p] = M[q] @ undo
        t[p] = M[q] @ (centre[p] - undo @ centre[p]) + t[q]
    return M, t


def blended(points: np.ndarray, weights: np.ndarray, M: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(p, 3) ``points`` moved by the part motions (M (k, 3, 3), t (k, 3)) blended by ``weights`` (p, k)."""
    return np.einsum("pk,kij,pj->pi", weights, M, points) + weights @ t


def unposed_target(target: np.ndarray, fitted: np.ndarray, source_rest: np.ndarray, faces: np.ndarray,
                   seg: Segmentation, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(k, 3) the target's own vertices ``target`` turned back to the source's rest pose with the fitted template
    ``fitted`` (part_unposing), each blending the motions as the point of the template it sits on does (its
    face (k,) and barycentric coordinates bary (k, 3) there: solver.registration.carry's map)."""
    M, t = part_unposing(fitted, source_rest, faces, seg)
    W = soft_part_weights(faces, seg.labels, seg.n_parts)
    return blended(target, np.einsum("kc,kcp->kp", bary, W[faces[face]]), M, t)
