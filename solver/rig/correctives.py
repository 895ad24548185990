"""Corrective shapes: what skinning the fitted skeleton leaves of the solved surface (flesh pressed by a hand, a
belly pushed by an arm, a limb the solve stretched), as a few morph targets with a weight per frame.

glTF (and every engine) applies morph targets to the bind pose, before skinning, so a frame's correction is
the residual taken back through each vertex's blended skinning matrix: d = A_v^-1 (x_v - s_v). Over a clip
these bind-space corrections are close to a low-rank matrix (the solve's deformations change smoothly with the
pose), and each is local: a bent knee's flesh follows the knee's angle, not the elbow's. So the correctives are,
region by region (the vertices a joint carries most), the first singular vectors of that region's corrections:
K shapes on the region's vertices (each only where it moves a vertex by more than a small share of the
tolerance), their K weights keyed per frame. K is the fewest that bring 99 % of the region's vertex-frames within
the tolerance. What they leave (a hand pressed into a hip, a sole held on the floor, which must stay within a
share of the tolerance: solver.rig.delivery.held_shares) is keyed: a shape at a key frame, blended linearly in
time to the next key, and a patch on a frame between where the blend is not close enough (frame_shapes), so
that every delivered vertex is within the tolerance and every held one within its share of it. Shapes on one
region rather than the whole body are what a rigger's correctives are, and they cost what they move: over the
whole body the same fidelity took twice the stored offsets; keys instead of a shape a frame take a third less
again (bench.rig_out, 58 frames).
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

# the share of the delivered vertices (over all frames) that must lie within the tolerance
WITHIN_SHARE = 0.99
# a corrective's entry moving a vertex by less than this share of the tolerance, at its largest weight, is dropped
SPARSE_SHARE = 0.05
# a shared shape is stored 8-bit where rounding it so moves a vertex by at most this share of the tolerance (what
# that leaves beyond a vertex's bound, the keyed shapes computed after it take exactly)
BYTE_SHARE = 0.1
# the shapes that move a rigid piece (an affine map: 12, and a base shape where a weight changes sign); a piece
# that needs correcting on fewer frames than this is corrected whole on each of them instead
PIECE_SHAPES = 13
# a frame between two keys may be patched on at most this share of the vertices a key moves, or it is a key
PATCH_SHARE = 0.5
# a delivered vertex may lie this share of the tolerance below the floor (float32 rounding of the file's keys)
FLOOR_SLACK = 1e-4
# a shape's offsets are stored as integers in steps of 1/quantum of its largest component (KHR_mesh_quantization;
# the weight carries the scale): 16-bit (a third of a micrometre on a centimetre's shape, for half the bytes of
# floats), or 8-bit where its steps are under BYTE_SHARE of the tolerance (a quarter of the bytes); a rigid
# piece's whole correction stays 32-bit float (FLOAT): a centimetre's move in 16-bit steps is a micrometre of
# noise, 1 % of the edges of a 2 mm ball joint
SHORT, BYTE, FLOAT = 32767, 127, 0


@dataclass
class Correctives:
    """Corrective shapes in the bind pose, each on the vertices it moves, and their weights per frame."""
    shapes: list[tuple[np.ndarray, np.ndarray]]  # per shape: welded vertex indices (c,) increasing, offsets (c, 3)
    weights: np.ndarray                          # (F, K) weight of each shape in each frame, in [0, 1]
    quanta: np.ndarray                           # (K,) SHORT or BYTE: the integers each shape's offsets are on

    @property
    def count(self) -> int:
        return len(self.shapes)

    @property
    def vertices(self) -> np.ndarray:
        """Every vertex a shape moves."""
        return np.unique(np.concatenate([v for v, _ in self.shapes])) if self.shapes else np.zeros(0, np.int64)

    def offsets(self, n: int) -> np.ndarray:
        """(F, n, 3) the bind-space offset of every vertex in every frame: the weights (F, K) times the shapes as
        one sparse (K, 3n) matrix (a loop over the shapes costs a temporary a shape, ten times the time)."""
        if not self.shapes:
            return np.zeros((len(self.weights), n, 3))
        shape_of = np.concatenate([np.full(3 * len(v), k) for k, (v, _) in enumerate(self.shapes)])
        column = np.concatenate([(3 * v[:, None] + np.arange(3)).ravel() for v, _ in self.shapes])
        value = np.concatenate([x.ravel() for _, x in self.shapes])
        S = sp.csc_matrix((value, (column, shape_of)), shape=(3 * n, self.count))  # duplicates (none) would add
        return np.ascontiguousarray((S @ self.weights.T).T).reshape(len(self.weights), n, 3)


def shape_scale(values: np.ndarray) -> float:
    """The largest component of a shape's offsets ``values`` (c, 3), what its integers are steps of."""
    return float(np.abs(values).max()) or 1.0


def on_grid(values: np.ndarray, quantum: int) -> np.ndarray:
    """A shape's offsets ``values`` (c, 3) rounded onto ``quantum`` steps of its largest component (FLOAT: to
    32-bit floats), as the GLB stores them (solver.rig.skeletal_glb): what is measured is what a viewer shows."""
    if quantum == FLOAT:
        return values.astype(np.float32).astype(np.float64)
    step = shape_scale(values) / quantum
    return np.rint(values / step) * step


def quantum(values: np.ndarray, scale: float, tolerance: float) -> int:
    """BYTE where rounding a shape's offsets ``values`` (c, 3) (bind units; ``scale`` of them in the frames')
    onto 8-bit steps moves a vertex by under BYTE_SHARE of ``tolerance``, else SHORT."""
    worst = np.sqrt(3.0) / 2.0 * shape_scale(values) / BYTE * scale
    return BYTE if worst <= BYTE_SHARE * tolerance else SHORT


def gridded(shapes: list[tuple[np.ndarray, np.ndarray]], weights: np.ndarray, quanta) -> Correctives:
    """Correctives of ``shapes`` with their offsets on the grid of their ``quanta`` (K,)."""
    quanta = np.asarray(quanta, int).reshape(len(shapes))
    return Correctives([(v, on_grid(x, q)) for (v, x), q in zip(shapes, quanta)], weights, quanta)


def blended_skinning(weights: sp.csr_matrix, matrices: np.ndarray) -> np.ndarray:
    """(F, n, 3, 4) each vertex's blended skinning matrix sum_j w_vj M_j of (F, J, 4, 4) ``matrices``."""
    J = matrices.shape[1]
    return np.stack([(weights @ M[:, :3, :].reshape(J, 12)).reshape(-1, 3, 4) for M in matrices])


def skinned_points(blended: np.ndarray, bind: np.ndarray) -> np.ndarray:
    """(F, n, 3) the bind positions ``bind`` (n, 3) (or per frame (F, n, 3)) under ``blended`` (F, n, 3, 4)."""
    P = np.broadcast_to(bind, blended.shape[:2] + (3,))
    return np.einsum("fnij,fnj->fni", blended[..., :3], P) + blended[..., 3]


def corrective_shapes(blended: np.ndarray, bind: np.ndarray, frames: np.ndarray, tolerance: float,
                      regions: np.ndarray, shares: np.ndarray | None = None, pieces: np.ndarray | None = None,
                      floor: tuple[np.ndarray, float, float] | None = None) -> Correctives:
    """The Correctives that bring skinned ``bind`` (n, 3) under ``blended`` (F, n, 3, 4) onto ``frames``
    (F, n, 3) to within ``tolerance`` (the frames' units), each vertex-frame within its ``shares`` (F, n) of it
    (None: all of it; what touches something, less): each of the ``regions`` (n,) labels' shared shapes
    (clip_shapes), then keyed shapes for the vertices still beyond their bound (frame_shapes). ``pieces`` (n,):
    each vertex's rigid piece (a plate bound whole to one joint; -1: none); a piece is not in the shared or keyed
    shapes, and is corrected whole, onto the solved frame, by a shape of that frame alone on each frame where one
    of its vertices is beyond its bound: it stays rigid. ``floor``
    (up (3,), ground height, near): a vertex that would lie lower than the ground (or than its solved frame,
    where that is lower), or lower than its solved frame within ``near`` of the ground, is beyond its bound too:
    a sole may not sink into the floor, nor pull down what lies on the floor between its vertices (the
    template's vertices, where the quality is measured, sit between the target's)."""
    n_frames, n = len(frames), len(bind)
    skinned = skinned_points(blended, bind)
    residual = frames - skinned
    bound = np.full((n_frames, n), float(tolerance))
    if shares is not None:
        bound *= shares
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
    weights, shapes = clip_shapes(shared, linear, tolerance, regions[vertices])
    scale = np.abs(np.linalg.det(linear)).mean() ** (1.0 / 3.0)  # of the bind space in the frames' units
    out, used = [], []
    for k, (at, shape) in enumerate(shapes):  # each only where it moves a vertex by over SPARSE_SHARE of tolerance
        kept = np.linalg.norm(shape, axis=1) * scale >= SPARSE_SHARE * tolerance
        if kept.any():
            out.append((vertices[at[kept]], shape[kept]))
            used.append(k)
    corrected = gridded(out, weights[:, used], [quantum(x, scale, tolerance) for _, x in out])
    left = deltas - corrected.offsets(n)[:, vertices]  # (its offsets as delivered: on their grid)
    beyond = np.linalg.norm(np.einsum("fnij,fnj->fni", linear, left), axis=2) > bound[:, vertices]
    if floor is not None:  # what the shared shapes leave under the floor
        below = (frames[:, vertices] - np.einsum("fnij,fnj->fni", linear, left)) @ floor[0] < lowest[:, vertices]
        beyond |= below
    beyond &= ~rigid[vertices][None]

    def within(f: int, at: np.ndarray, correction: np.ndarray) -> np.ndarray:
        """(c,) whether ``correction`` (c, 3) brings the vertices ``at`` (into ``vertices``) of frame ``f``
        within their bounds (and not under the floor)."""
        gap = np.einsum("nij,nj->ni", linear[f, at], left[f, at] - correction)
        ok = np.linalg.norm(gap, axis=1) <= bound[f, vertices[at]]
        if floor is not None:
            ok &= (frames[f, vertices[at]] - gap) @ floor[0] >= lowest[f, vertices[at]]
        return ok

    shapes, weights = frame_shapes(left, beyond, within)
    quanta = [SHORT] * len(shapes)
    whole = whole[:, vertices]
    for f in np.flatnonzero(whole.any(axis=1)):  # a piece onto its solved frame, on that frame alone: a blend
        at = np.flatnonzero(whole[f])            # of two frames' corrections would bend it
        shapes.append((at, left[f, at]))
        weights.append(np.eye(n_frames)[f])
        quanta.append(FLOAT)
    keyed = gridded([(vertices[at], values) for at, values in shapes],
                    np.stack(weights, axis=1) if weights else np.zeros((n_frames, 0)), quanta)
    return Correctives(moved.shapes + corrected.shapes + keyed.shapes,
                       np.concatenate([moved.weights, corrected.weights, keyed.weights], axis=1),
                       np.concatenate([moved.quanta, corrected.quanta, keyed.quanta]))


def frame_shapes(left: np.ndarray, beyond: np.ndarray, within
                 ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray]]:
    """(shapes (indices, offsets (c, 3)), their weights (F,) each) that correct the ``beyond`` (F, a) vertices of
    each frame by what the clip's shapes ``left`` (F, a, 3). A planted sole or a hand held on a hip needs a
    correction that changes slowly from frame to frame, so it is keyed: a key frame's shape is its correction
    exactly, and the frames between two keys take the two shapes blended linearly in time (what glTF's LINEAR
    weights do between keys anyway), plus a patch of their own on the vertices the blend does not hold
    (``within(f, at, correction)``: (c,) bool). Each next key is the one whose span stores the fewest offsets a
    frame (its own and its patches', each patch at most PATCH_SHARE of the keys' vertices). Rigid pieces are not keyed: a blend of two frames' corrections
    would bend them (corrective_shapes corrects a piece whole on the frame that needs it)."""
    n_frames, a = beyond.shape
    needing = np.flatnonzero(beyond.any(axis=1))
    if len(needing) == 0:
        return [], []

    keys = [(np.flatnonzero(b), left[f, np.flatnonzero(b)]) for f, b in enumerate(beyond)]  # each frame's own

    def blended(f: int, start: int, end: int) -> list | None:
        """The patch (vertices, offsets) of frame f between keys ``start`` and ``end``, None where too big."""
        t = (f - start) / (end - start)
        (at0, s0), (at1, s1) = keys[start], keys[end]
        correction = np.zeros((a, 3))
        correction[at0] += (1 - t) * s0
        correction[at1] += t * s1
        touched = np.union1d(np.union1d(at0, at1), np.flatnonzero(beyond[f]))
        patch = touched[~within(f, touched, correction[touched])]
        if len(patch) > PATCH_SHARE * max(len(at0), len(at1), 1):
            return None
        return [patch, left[f, patch] - correction[patch]]

    shapes, weights = [], []
    start = int(needing[0])
    tent = np.zeros(n_frames)
    tent[start] = 1.0
    while start < needing[-1]:
        end, patches = start + 1, []
        cost = len(keys[end][0])  # offsets stored per frame the span covers: the next key's and the patches'
        for later in range(start + 2, n_frames):  # the next key that stores the fewest offsets a frame
            trial = [blended(f, start, later) for f in range(start + 1, later)]
            if any(p is None for p in trial):
                break
            stored = (len(keys[later][0]) + sum(len(at) for at, _ in trial)) / (later - start)
            if stored < cost:
                end, patches, cost = later, trial, stored
        shapes.append(keys[start])
        steps = np.arange(start, end + 1)
        tent[steps] = 1.0 - (steps - start) / (end - start)
        weights.append(tent)
        tent = np.zeros(n_frames)
        tent[steps] = (steps - start) / (end - start)
        for f, (at, values) in zip(range(start + 1, end), patches):
            if len(at):
                shapes.append((at, values))
                weights.append(np.eye(n_frames)[f])
        start = end
    shapes.append(keys[start])
    weights.append(tent)
    return [(at, values) for at, values in shapes if len(at)], [w for (at, _), w in zip(shapes, weights) if len(at)]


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
    return gridded(shapes, np.concatenate(weights, axis=1) if weights else np.zeros((n_frames, 0)),
                   np.full(len(shapes), SHORT))


def clip_shapes(deltas: np.ndarray, linear: np.ndarray, tolerance: float, regions: np.ndarray
                ) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """(weights (F, K), K shapes (indices into the a vertices, offsets (c, 3))) of the bind-space ``deltas``
    (F, a, 3): for each of the ``regions`` (a,) labels, the fewest singular vectors of its vertices' deltas that
    leave WITHIN_SHARE of its vertex-frames within ``tolerance`` once taken through ``linear`` (F, a, 3, 3),
    weights in [0, 1]."""
    weights, shapes = [], []
    for region in np.unique(regions):
        at = np.flatnonzero(regions == region)
        if not deltas[:, at].any():
            continue
        w, s = region_shapes(deltas[:, at], linear[:, at], tolerance)
        weights.append(w)
        shapes += [(at, shape) for shape in s]
    return (np.concatenate(weights, axis=1) if weights else np.zeros((len(deltas), 0))), shapes


def region_shapes(deltas: np.ndarray, linear: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """(weights (F, K), shapes (K, a, 3)) of the fewest singular vectors of the bind-space ``deltas`` (F, a, 3)
    that leave WITHIN_SHARE of the vertex-frames within ``tolerance`` once taken through ``linear`` (F, a, 3, 3),
    weights in [0, 1]."""
    n_frames, a = deltas.shape[:2]
    U, S, Vt = np.linalg.svd(deltas.reshape(n_frames, -1), full_matrices=False)
    for K in range(1, len(S) + 1):
        approx = ((U[:, :K] * S[:K]) @ Vt[:K]).reshape(n_frames, a, 3)
        left = np.linalg.norm(np.einsum("fnij,fnj->fni", linear, deltas - approx), axis=2)
        if np.count_nonzero(left <= tolerance) >= WITHIN_SHARE * left.size:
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
