"""The target's own skeleton posed to fit a solved surface: one rotation per joint and frame (and the root's
translation), so that linear blend skinning of the target's mesh reproduces the solved frames.

Down the hierarchy, each joint's motion from its rest is the rotation about its pivot (placed by its parent's
fitted motion; the root's pivot is free: its translation) that best carries its vertices onto the solved frame:
weighted least squares (Kabsch), each vertex by its skin weight to the joint, its target the solved position less
what the joints fitted before put there (a vertex shared with the parent is then exact; the weight it keeps on
joints not yet fitted is taken to move with this one). A closed form per joint, for all frames at once, so a
frame needs no start from the last one and frames do not drift. Then a few sweeps of block coordinate descent
on the whole skinning's least squares (``refined``) take out what that first fit's assumption left.

A joint that carries no vertex, or whose vertices lie on a line (a rotation about it is not seen), moves with
its parent: its local rotation stays its rest's.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

# a joint whose total skin weight is under this carries nothing to fit (its motion is its parent's)
MIN_WEIGHT = 1e-6
# the second singular value of a joint's weighted covariance under this share of its first: its vertices are
# (near) collinear and a turn about their line is unseen (the parent's motion is kept)
MIN_SPREAD = 1e-6
# block coordinate sweeps after the first fit (docs/sequences.md "The result on your rig": the skinned residual on
# the studio clip 4.3 mm mean after the first fit, 2.9 after one sweep, 2.6 after two, 2.3 after four; a sweep
# costs about 6 ms a frame at 15k vertices)
REFINE_SWEEPS = 1


@dataclass
class JointFit:
    """The fitted skeleton of F frames: every node's local TRS as solver.io.skinning.animated_trs gives it
    (rest TRS everywhere except the joints' rotations and the root joint's translation)."""
    trs: list                   # per node [translation (F, 3), rotation xyzw (F, 4), scale (F, 3)]
    moved: np.ndarray           # (J,) bool: the joint was fitted (False: it moved with its parent)
    seconds: float              # time of the fit


def _kabsch(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (F, 3, 3), found (F,)) the rotations R maximising trace(R H) for (F, 3, 3) covariances
    H = sum w (r - o)(x - o')^T; not found (R the identity) where the points are (near) collinear."""
    U, s, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2).copy(), np.swapaxes(U, 1, 2)
    V[:, :, 2] *= np.where(np.linalg.det(V @ Ut) < 0, -1.0, 1.0)[:, None]
    found = (s[:, 0] > 0) & (s[:, 1] > MIN_SPREAD * s[:, 0])
    return np.where(found[:, None, None], V @ Ut, np.eye(3)), found


def joint_order(parents: np.ndarray) -> np.ndarray:
    """(J,) joint indices with every parent before its children."""
    depth = np.zeros(len(parents), np.int64)
    for j in range(len(parents)):
        p = parents[j]
        while p >= 0:
            depth[j] += 1
            p = parents[p]
    return np.argsort(depth, kind="stable")


def descendants(parents: np.ndarray) -> sp.csr_matrix:
    """(J, J) D[k, j] = 1 where joint k is j or below it."""
    rows, cols = [], []
    for k in range(len(parents)):
        j = k
        while j >= 0:
            rows.append(k), cols.append(j)
            j = parents[j]
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(parents),) * 2)


def fit_joints(skinned, frames: np.ndarray, emphasis: np.ndarray | None = None) -> JointFit:
    """The JointFit of ``skinned`` (solver.io.skinned_mesh.SkinnedMesh, welded) to solved ``frames`` (F, n, 3) on its
    welded vertices, in the scene's units; ``emphasis`` (n,): each vertex's weight in the fit beside its skin
    weight (a rigid piece's vertices, which must follow their bone exactly, above the flesh's)."""
    import time
    tic = time.perf_counter()
    doc, W, rest = skinned.doc, skinned.weights.tocsr(), skinned.rest
    frames = np.asarray(frames, np.float64)
    n_frames, J = len(frames), W.shape[1]
    world0 = doc.world_matrices()[0]
    pivots = world0[skinned.joint_nodes][:, :3, 3]        # (J, 3) joints at rest, in the scene
    columns = W.tocsc()
    # a joint that carries nothing itself is placed by what its subtree carries (a root or a spine bone of no
    # weight still moves its children's pivots): the subtree's weight, all taken to move with it at first
    below = (W @ descendants(skinned.joint_parents)).tocsc()
    moved = np.zeros(J, bool)
    motions = np.tile(np.eye(4), (n_frames, J, 1, 1))      # world motion of each joint from its rest
    known = np.zeros((J, n_frames, 3, 4))                  # the fitted joints' motions, zero for the others
    fitted = np.zeros(J)
    for j in joint_order(skinned.joint_parents):
        p = skinned.joint_parents[j]
        parent = motions[:, p] if p >= 0 else np.tile(np.eye(4), (n_frames, 1, 1))
        weights = columns if columns[:, j].sum() > MIN_WEIGHT else below
        rows = weights.indices[weights.indptr[j]:weights.indptr[j + 1]]
        R = None
        if weights.data[weights.indptr[j]:weights.indptr[j + 1]].sum() > MIN_WEIGHT:
            # what the fitted joints put at these vertices, and the weight left to this joint and the unfitted
            sub = W[rows]
            blend = (sub @ known.reshape(J, -1)).reshape(len(rows), n_frames, 3, 4)
            done = np.einsum("sfij,sj->fsi", blend[..., :3], rest[rows]) + blend[..., 3].transpose(1, 0, 2)
            left = 1.0 - sub @ fitted                      # (s,)
            target = frames[:, rows] - done                # = left · (this joint's motion of rest), where exact
            P = rest[rows]
            rho = weights.data[weights.indptr[j]:weights.indptr[j + 1]]  # each vertex by its weight to the joint
            if emphasis is not None:
                rho = rho * emphasis[rows]
            if p < 0:  # the root: about the weighted centroids, its translation free
                o = (rho[:, None] * left[:, None] * P).sum(0) / (rho * left).sum()
                o_to = np.einsum("s,fsi->fi", rho, target) / (rho * left).sum()
            else:      # about its pivot, where the parent's motion carries it
                o = pivots[j]
                o_to = np.einsum("fij,j->fi", parent[:, :3, :3], o) + parent[:, :3, 3]
            H = np.einsum("s,si,fsj->fij", rho, P - o, target - left[None, :, None] * o_to[:, None, :])
            R, found = _kabsch(H)
        if R is None or not found.any():
            motions[:, j] = parent
        else:
            moved[j] = True
            motions[:, j, :3, :3] = np.where(found[:, None, None], R, parent[:, :3, :3])
            motions[:, j, :3, 3] = np.where(found[:, None], o_to - np.einsum("fij,j->fi", R, o), parent[:, :3, 3])
        known[j], fitted[j] = motions[:, j, :3, :], 1.0
    motions = refined(skinned, frames, motions, pivots, emphasis)
    trs = local_joint_trs(skinned, motions, world0)
    return JointFit(trs, moved, time.perf_counter() - tic)


def _blocks(skinned, pivots: np.ndarray, emphasis: np.ndarray) -> list:
    """Per joint j, what a turn R of it does to the skinned vertices, every other joint's world rotation kept and
    each pivot carried by its parent: vertex v moves by R a_v (plus what does not depend on R), with
    a_v = w_vj (r_v - p_j) + sum over j's descendants k of w_vk (p_c(k) - p_j), c(k) the child of j on the way to
    k. (rows (s,), a (s, 3), the vertices' emphasis (s,)), None for a joint that carries nothing."""
    W, rest, parents = skinned.weights.tocsr(), skinned.rest, skinned.joint_parents
    columns = W.tocsc()
    children = [[] for _ in range(len(parents))]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    blocks = []
    for j in range(len(parents)):
        via = {j: j}                                       # each joint of the subtree -> the child it is under
        stack = [(c, c) for c in children[j]]
        while stack:
            k, c = stack.pop()
            via[k] = c
            stack.extend((g, c) for g in children[k])
        subtree = np.fromiter(via, np.int64)
        rows = np.unique(columns[:, subtree].indices)
        if len(rows) == 0:
            blocks.append(None)
            continue
        sub = W[rows][:, subtree].toarray()                # (s, |subtree|), j first
        offsets = pivots[[via[k] for k in subtree]] - pivots[j]
        a = sub[:, 1:] @ offsets[1:] + sub[:, :1] * (rest[rows] - pivots[j])
        blocks.append((rows, a, emphasis[rows]))
    return blocks


def refined(skinned, frames: np.ndarray, motions: np.ndarray, pivots: np.ndarray,
            emphasis: np.ndarray | None = None, sweeps: int | None = None) -> np.ndarray:
    """(F, J, 4, 4) ``motions`` improved by block coordinate descent on the skinning's least squares: each joint's
    world rotation (the root's with its translation) set, in turn down the hierarchy, to the one that best fits
    the whole skinned surface with every other rotation kept (a closed form: Kabsch on _blocks), REFINE_SWEEPS
    times. Where the first fit took a joint's unfitted children to move with it, this undoes the bias: each
    sweep lowers the residual."""
    sweeps = REFINE_SWEEPS if sweeps is None else sweeps
    W, rest, parents = skinned.weights.tocsr(), skinned.rest, skinned.joint_parents
    n_frames, J = motions.shape[:2]
    emphasis = np.ones(len(rest)) if emphasis is None else emphasis
    blocks, order = _blocks(skinned, pivots, emphasis), joint_order(parents)
    root = int(np.flatnonzero(parents < 0)[0])
    R = motions[:, :, :3, :3].copy()
    q_root = np.einsum("fij,j->fi", motions[:, root, :3, :3], pivots[root]) + motions[:, root, :3, 3]
    # vertex-major (n, F, 3): a block's rows are then one gather, and every product below one matrix product
    target = np.ascontiguousarray(np.asarray(frames).transpose(1, 0, 2))
    blend = (W @ motions[:, :, :3, :].transpose(1, 0, 2, 3).reshape(J, -1)).reshape(len(rest), n_frames, 3, 4)
    skinned_now = np.einsum("sfij,sj->sfi", blend[..., :3], rest) + blend[..., 3]

    def turned(a: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """(s, F, 3): every row of a (s, 3) by every frame's rotation (F, 3, 3)."""
        return (a @ rotations.transpose(2, 0, 1).reshape(3, -1)).reshape(len(a), n_frames, 3)

    for _ in range(sweeps):
        for j in order:
            if blocks[j] is None:
                continue
            rows, a, e = blocks[j]
            before = turned(a, R[:, j])                      # what R_j puts there now
            b = target[rows] - skinned_now[rows] + before
            if j == root:  # its translation too: about the weighted centroids
                b += q_root[None]
                a_mean = (e[:, None] * a).sum(0) / e.sum()
                b_mean = np.einsum("s,sfi->fi", e, b) / e.sum()
                H = ((e[:, None] * (a - a_mean)).T @ (b - b_mean[None]).reshape(len(rows), -1))
            else:
                H = (e[:, None] * a).T @ b.reshape(len(rows), -1)
            turn, found = _kabsch(H.reshape(3, n_frames, 3).transpose(1, 0, 2))
            turn = np.where(found[:, None, None], turn, R[:, j])
            skinned_now[rows] += turned(a, turn) - before
            if j == root:
                moved = np.where(found[:, None], b_mean - np.einsum("fij,j->fi", turn, a_mean), q_root)
                skinned_now += (moved - q_root)[None]
                q_root = moved
            R[:, j] = turn
    out = np.tile(np.eye(4), (n_frames, J, 1, 1))
    q = np.zeros((n_frames, J, 3))                          # each pivot where its parent carries it
    for j in order:
        p = parents[j]
        q[:, j] = q_root if p < 0 else q[:, p] + np.einsum("fij,j->fi", R[:, p], pivots[j] - pivots[p])
        out[:, j, :3, :3] = R[:, j]
        out[:, j, :3, 3] = q[:, j] - np.einsum("fij,j->fi", R[:, j], pivots[j])
    return out


def local_joint_trs(skinned, motions: np.ndarray, world0: np.ndarray) -> list:
    """Every node's local TRS (animated_trs's layout) that puts the joints at ``motions`` (F, J, 4, 4) from their
    rest ``world0`` (nodes, 4, 4): a joint's rotation from its parent node's posed frame, the root joint's
    translation too; the other nodes, and every scale and non-root translation, at rest."""
    from solver.io.gltf_scene import local_trs
    doc = skinned.doc
    nodes, parents = doc.gltf.nodes, doc.parents
    n_frames = len(motions)
    trs = [[np.tile(x, (n_frames, 1)) for x in local_trs(node)] for node in nodes]
    joint_of = {int(node): j for j, node in enumerate(skinned.joint_nodes)}
    posed: dict[int, np.ndarray] = {}

    def world(node: int) -> np.ndarray:
        """(F, 4, 4) the posed world matrix of a node: a joint's its fitted motion, the others' from their parent."""
        if node in posed:
            return posed[node]
        if node in joint_of:
            out = motions[:, joint_of[node]] @ world0[node]
        elif parents[node] >= 0:
            out = world(parents[node]) @ (np.linalg.inv(world0[parents[node]]) @ world0[node])
        else:
            out = np.tile(world0[node], (n_frames, 1, 1))
        posed[node] = out
        return out

    for j, node in enumerate(skinned.joint_nodes):
        node = int(node)
        up = parents[node]
        local = world(node) if up < 0 else np.linalg.inv(world(up)) @ world(node)
        scale = trs[node][2]
        linear = local[:, :3, :3] / scale[:, None, :]
        U, _, Vt = np.linalg.svd(linear)                  # the nearest rotation (what a scaled parent leaves)
        q = Rotation.from_matrix(U @ Vt).as_quat()
        # q and -q are one rotation: keep each key on the side of the last, so that a linear key interpolation
        # (Blender's curves of the components) turns the short way
        flips = np.cumprod(np.where(np.einsum("fi,fi->f", q[1:], q[:-1]) < 0, -1.0, 1.0))
        q[1:] *= flips[:, None]
        trs[node][1] = q
        if skinned.joint_parents[j] < 0:
            trs[node][0] = local[:, :3, 3].copy()
    return trs
