"""Corrective shapes: what skinning the fitted skeleton leaves of the solved surface (flesh pressed by a hand, a
belly pushed by an arm, a limb the solve stretched), as a few morph targets with a weight per frame.

glTF (and every engine) applies morph targets to the bind pose, before skinning, so a frame's correction is
the residual taken back through each vertex's blended skinning matrix: d = A_v^-1 (x_v - s_v). Over a clip
these bind-space corrections are close to a low-rank matrix (the solve's deformations change smoothly with the
pose), so the correctives are its first singular vectors: K shapes, each only on the vertices it moves by
more than a small share of the tolerance, and K weights keyed per frame, each in [0, 1] (non_negative). K is
the fewest that bring 99 % of the delivered vertex-frames within the tolerance; the last 1 % (a hand pressed into
a hip) get a shape of their own on the frame that needs it, so that every delivered vertex is within the
tolerance, and every held one (on the ground, on another surface) within a hundredth of it.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

# the share of the delivered vertices (over all frames) that must lie within the tolerance
WITHIN_SHARE = 0.99
# a corrective's entry moving a vertex by less than this share of the tolerance, at its largest weight, is dropped
SPARSE_SHARE = 0.05
# a held vertex (on the ground, touching another surface) is delivered within this share of the tolerance: the
# solve put it there to keep a contact or to stay out of what it touches, which a millimetre would undo
HELD_SHARE = 0.01
# the shapes that move a rigid piece (an affine map: 12, and a base shape where a weight changes sign); a piece
# that needs correcting on fewer frames than this is corrected whole on each of them instead
PIECE_SHAPES = 13
# a delivered vertex may lie this share of the tolerance below the floor (float32 rounding of the file's keys)
FLOOR_SLACK = 1e-4


@dataclass
class Correctives:
    """Corrective shapes in the bind pose, each on the vertices it moves, and their weights per frame."""
    shapes: list[tuple[np.ndarray, np.ndarray]]  # per shape: welded vertex indices (c,) increasing, offsets (c, 3)
    weights: np.ndarray                          # (F, K) weight of each shape in each frame, in [0, 1]

    @property
    def count(self) -> int:
        return len(self.shapes)

    @property
    def vertices(self) -> np.ndarray:
        """Every vertex a shape moves."""
        return np.unique(np.concatenate([v for v, _ in self.shapes])) if self.shapes else np.zeros(0, np.int64)

    def offsets(self, n: int) -> np.ndarray:
        """(F, n, 3) the bind-space offset of every vertex in every frame."""
        out = np.zeros((len(self.weights), n, 3))
        for k, (vertices, values) in enumerate(self.shapes):
            out[:, vertices] += self.weights[:, k, None, None] * values[None]
        return out


def blended_skinning(weights: sp.csr_matrix, matrices: np.ndarray) -> np.ndarray:
    """(F, n, 3, 4) each vertex's blended skinning matrix sum_j w_vj M_j of (F, J, 4, 4) ``matrices``."""
    J = matrices.shape[1]
    return np.stack([(weights @ M[:, :3, :].reshape(J, 12)).reshape(-1, 3, 4) for M in matrices])


def skinned_points(blended: np.ndarray, bind: np.ndarray) -> np.ndarray:
    """(F, n, 3) the bind positions ``bind`` (n, 3) (or per frame (F, n, 3)) under ``blended`` (F, n, 3, 4)."""
    P = np.broadcast_to(bind, blended.shape[:2] + (3,))
    return np.einsum("fnij,fnj->fni", blended[..., :3], P) + blended[..., 3]


def corrective_shapes(blended: np.ndarray, bind: np.ndarray, frames: np.ndarray, tolerance: float,
                      held: np.ndarray | None = None, pieces: np.ndarray | None = None,
                      floor: tuple[np.ndarray, float, float] | None = None) -> Correctives:
    """The Correctives that bring skinned ``bind`` (n, 3) under ``blended`` (F, n, 3, 4) onto ``frames``
    (F, n, 3) to within ``tolerance`` (the frames' units), and the ``held`` (F, n) vertices to within HELD_SHARE
    of it: the clip's shared shapes (clip_shapes), then, for every frame that still has a vertex beyond its
    bound, one shape of just those vertices keyed on that frame. ``pieces`` (n,): each vertex's rigid piece (a
    plate bound whole to one joint; -1: none); a piece is not in the shared shapes, and is corrected whole, onto
    the solved frame, on each frame where one of its vertices is beyond its bound: it stays rigid. ``floor``
    (up (3,), ground height, near): a vertex that would lie lower than the ground (or than its solved frame,
    where that is lower), or lower than its solved frame within ``near`` of the ground, is beyond its bound too:
    a sole may not sink into the floor, nor pull down what lies on the floor between its vertices (the
    template's vertices, where the quality is measured, sit between the target's)."""
    n_frames, n = len(frames), len(bind)
    skinned = skinned_points(blended, bind)
    residual = frames - skinned
    bound = np.full((n_frames, n), float(tolerance))
    if held is not None:
        bound[held] *= HELD_SHARE
    far = np.linalg.norm(residual, axis=2) > bound
    if floor is not None:
        height = frames @ floor[0]
        lowest = np.where(height < floor[1] + floor[2], height, np.minimum(height, floor[1])) - FLOOR_SLACK * tolerance
        far |= skinned @ floor[0] < lowest
    pieces = np.full(n, -1) if pieces is None else np.asarray(pieces)
    rigid = pieces >= 0
    moved = piece_shapes(blended, bind, residual, pieces, far)
    if moved.count:  # what the rigid pieces' shapes leave
        residual = residual - np.einsum("fnij,fnj->fni", blended[..., :3], moved.offsets(n))
        far[:, rigid] = np.linalg.norm(residual[:, rigid], axis=2) > bound[:, rigid]
    whole = np.zeros_like(far)
    for f in np.flatnonzero((far & rigid).any(axis=1)):
        whole[f, rigid] = np.isin(pieces[rigid], pieces[far[f] & rigid])
    far &= ~rigid
    vertices = np.flatnonzero((far | whole).any(axis=0))
    if len(vertices) == 0:
        return moved
    linear = blended[:, vertices, :, :3]
    deltas = np.linalg.solve(linear, residual[:, vertices, :, None])[..., 0]
    shared = deltas * ~rigid[vertices][None, :, None]
    shared[~far.any(axis=1)] = 0.0                          # a frame within the tolerance is not corrected
    weights, shapes = clip_shapes(shared, linear, tolerance, far.size - far[:, vertices].size)
    scale = np.abs(np.linalg.det(linear)).mean() ** (1.0 / 3.0)  # of the bind space in the frames' units
    out = []
    for shape in shapes:  # each only where it moves a vertex by more than a small share of the tolerance
        kept = np.linalg.norm(shape, axis=1) * scale >= SPARSE_SHARE * tolerance
        out.append((vertices[kept], shape[kept]))
    corrected = Correctives(out, weights)
    left = deltas - corrected.offsets(n)[:, vertices]
    beyond = np.linalg.norm(np.einsum("fnij,fnj->fni", linear, left), axis=2) > bound[:, vertices]
    if floor is not None:  # what the shared shapes leave under the floor
        below = (frames[:, vertices] - np.einsum("fnij,fnj->fni", linear, left)) @ floor[0] < lowest[:, vertices]
        beyond |= below
    beyond = (beyond & ~rigid[vertices][None]) | whole[:, vertices]
    extra = []
    for f in np.flatnonzero(beyond.any(axis=1)):
        out.append((vertices[beyond[f]], left[f, beyond[f]]))
        extra.append(np.eye(n_frames)[f])
    if extra:
        weights = np.concatenate([weights, np.stack(extra, axis=1)], axis=1)
    return Correctives(moved.shapes + out, np.concatenate([moved.weights, weights], axis=1))


def piece_shapes(blended: np.ndarray, bind: np.ndarray, residual: np.ndarray, pieces: np.ndarray,
                 far: np.ndarray) -> Correctives:
    """Correctives that move each rigid piece with a vertex ``far`` (F, n) from its ``residual`` (F, n, 3) onto
    the solved frames: a piece bound whole to one joint has one skinning matrix A, and a rigid piece carried
    by the solve is at T(bind) with T rigid, so its bind-space correction A^-1 T b - b is an affine function of
    the bind position b, in every frame: 12 shapes on the piece's vertices (b's coordinates and 1, in each
    axis), their weights the affine map's entries per frame (least squares, exact for a rigid piece). A few
    weights a frame instead of a shape a frame, and the piece stays rigid between keys too (to first order);
    only for a piece that needs correcting on more than PIECE_SHAPES frames."""
    n_frames = len(residual)
    shapes, weights = [], []
    for piece in np.unique(pieces[(pieces >= 0) & far.any(axis=0)]):
        at = np.flatnonzero(pieces == piece)
        if np.count_nonzero(far[:, at].any(axis=1)) <= PIECE_SHAPES:
            continue  # cheaper as the piece whole on the frames that need it (corrective_shapes)
        deltas = np.linalg.solve(blended[:, at, :, :3], residual[:, at, :, None])[..., 0]   # (F, p, 3)
        basis = np.concatenate([bind[at] - bind[at].mean(axis=0), np.ones((len(at), 1))], axis=1)   # (p, 4)
        coefficients = np.linalg.lstsq(basis, deltas.transpose(1, 0, 2).reshape(len(at), -1), rcond=None)[0]
        w = coefficients.reshape(4, n_frames, 3).transpose(1, 0, 2).reshape(n_frames, 12)   # (F, 4 * 3)
        axes = np.eye(3)
        basis_shapes = (basis.T[:, :, None, None] * axes[None, None]).transpose(0, 2, 1, 3).reshape(12, len(at), 3)
        w, basis_shapes = non_negative(w, basis_shapes)
        shapes += [(at, shape) for shape in basis_shapes]
        weights.append(w)
    return Correctives(shapes, np.concatenate(weights, axis=1) if weights else np.zeros((n_frames, 0)))


def clip_shapes(deltas: np.ndarray, linear: np.ndarray, tolerance: float, within_elsewhere: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """(weights (F, K), shapes (K, a, 3)) of the fewest singular vectors of the bind-space ``deltas`` (F, a, 3)
    that leave WITHIN_SHARE of the vertex-frames within ``tolerance`` once taken through ``linear`` (F, a, 3, 3)
    (``within_elsewhere``: the vertex-frames outside ``deltas``, all within), weights in [0, 1]."""
    n_frames, a = deltas.shape[:2]
    U, S, Vt = np.linalg.svd(deltas.reshape(n_frames, -1), full_matrices=False)
    total = within_elsewhere + n_frames * a
    for K in range(1, len(S) + 1):
        approx = ((U[:, :K] * S[:K]) @ Vt[:K]).reshape(n_frames, a, 3)
        left = np.linalg.norm(np.einsum("fnij,fnj->fni", linear, deltas - approx), axis=2)
        if within_elsewhere + np.count_nonzero(left <= tolerance) >= WITHIN_SHARE * total:
            break
    return non_negative(U[:, :K] * S[:K], Vt[:K].reshape(K, a, 3))


def non_negative(weights: np.ndarray, shapes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same offsets (weights (F, K) @ shapes (K, a, 3)) with every weight in [0, 1]: each shape shifted by
    its lowest weight (what it takes away then goes into one more shape, weighted 1 in every frame) and scaled
    by its range, after turning each to the side where its weights are mostly positive (a shape with weights of
    one sign then needs no shift, and a frame that needs none keeps weight 0). Blender clamps a shape key to its
    slider range, [0, 1] unless set."""
    side = np.where(-weights.min(axis=0) > weights.max(axis=0), -1.0, 1.0)
    weights, shapes = weights * side, shapes * side[:, None, None]
    low = np.minimum(weights.min(axis=0), 0.0)
    span = weights.max(axis=0) - low
    span = np.where(span > 0, span, 1.0)
    out_w, out_s = (weights - low) / span, shapes * span[:, None, None]
    if (low < 0).any():
        base = np.einsum("k,kad->ad", low, shapes)
        out_w = np.concatenate([out_w, np.ones((len(weights), 1))], axis=1)
        out_s = np.concatenate([out_s, base[None]])
    return out_w, out_s
