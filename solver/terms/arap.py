"""An as-rigid-as-possible shape term: the posed mesh as a local isometry of target_rest.

E_arap(V) = Σ_edges w_ij |(v_i − v_j) − R_i (t_i − t_j)|² with t = target_rest and
R_i the best rotation of vertex i's spokes (Sorkine & Alexa 2007). It states "locally an isometry of the target"
directly, where the paper's Laplacian offsets constrain low frequencies (limb
lengths) only weakly. One step is a local rotation fit and a global solve with
a proximal weight α, factorised once for the template.

Volume: a part's volume changes with pose even on the body model itself
(skinning compresses shoulders), and a normal offset added after the solve
would be undone by the next one, so the global solve itself closes ε of each
part's volume gap, as a linear constraint on the exact volume gradients
(Lagrange multipliers through the factorisation: x = y + Z (GᵀZ)⁻¹ (gap − Gᵀy)
with Z = (L + αI)⁻¹ G). Z costs 3k back-solves, so it is refreshed every
few steps; the gap itself is exact at every step.

Contacts: the contact pairs of the pose being solved also enter the global solve
(``PairSprings``), so that the shape step does not carry a touching hand off what
it touches: every pair further than a reach r from the point it touched (vertex i,
surface point b of its partner) adds w |x_i − x_b − d|², d its difference
shortened to r, the attraction w (|x_i − x_b| − r)² linearised at the current
mesh, as the pose step's residuals are. The pairs beyond r change from step to
step, so they are not factorised:
with M = (L + αI)⁻¹ Cᵀ (c back-solves once per pose) the system of the active
pairs S is solved by the Woodbury identity, (A + w C_Sᵀ C_S)⁻¹ r =
A⁻¹ r − M_S (I/w + C_S M_S)⁻¹ C_S A⁻¹ r, and so is its volume constraint.
"""
from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp

from solver.sparse_solve import factor_spd
from solver.terms.local_step import local_step_spokes

VOLUME_REFRESH = 5  # steps between recomputations of Z = (L + αI)⁻¹ G


@dataclass(frozen=True)
class ArapStep:
    """Template data of the ARAP step.

    edges (e, 2); weights (e,) clamped cotangent weights (mean 1); target (e, 3)
    edge vectors v_i − v_j of target_rest; first, second (n, e) sparse
    incidences of each edge's first and second vertex; signed = first − second;
    solve: the factorised (L + αI), taking (n,) or (n, c) right-hand sides.
    """
    edges: np.ndarray
    weights: np.ndarray
    target: np.ndarray
    first: sp.csr_matrix
    second: sp.csr_matrix
    signed: sp.csr_matrix
    alpha: float
    solve: object


def arap_step(reference_vertices: np.ndarray, F: np.ndarray, bridges: np.ndarray, alpha: float) -> ArapStep:
    """Factorise the global step of ARAP towards ``reference_vertices`` (n, 3) with proximal weight α.

    Cotangent weights are clamped at a small positive value so obtuse triangles
    cannot make the system indefinite, and normalised to mean 1; the bridges
    (b, 2) tying loose components to the body (solver.terms.components) are edges of
    weight 1.
    """
    n = len(reference_vertices)
    C = -igl.cotmatrix(reference_vertices, F).tocoo()
    upper = C.row < C.col
    i, j, w = C.row[upper], C.col[upper], C.data[upper]
    w = np.maximum(w, 1e-2 * np.abs(w).mean())
    w = w / w.mean()
    i, j, w = np.r_[i, bridges[:, 0]], np.r_[j, bridges[:, 1]], np.r_[w, np.ones(len(bridges))]
    e = np.arange(len(i))
    first = sp.csr_matrix((np.ones(len(i)), (i, e)), shape=(n, len(i)))
    second = sp.csr_matrix((np.ones(len(i)), (j, e)), shape=(n, len(i)))
    signed = (first - second).tocsr()
    L = signed @ sp.diags(w) @ signed.T
    A = (L + alpha * sp.identity(n)).tocsc()
    return ArapStep(edges=np.column_stack([i, j]).astype(np.int64), weights=w,
                    target=reference_vertices[i] - reference_vertices[j],
                    first=first, second=second, signed=signed, alpha=alpha, solve=factor_spd(A))


def _cofactors(x: np.ndarray) -> np.ndarray:
    """(9, n) cofactors of the n matrices x (9, n), row-major entries as rows: det·X^-T, each row of
    the result the cross product of the other two rows of X."""
    a0, a1, a2, b0, b1, b2, c0, c1, c2 = x
    return np.stack([b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0,
                     c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0,
                     a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def polar_rotations(S: np.ndarray, iterations: int = 6) -> np.ndarray:
    """(n, 3, 3) rotation nearest to each S (n, 3, 3): the orthogonal polar factor.

    Scaled Newton iteration X ← (γX + (γX)^-T)/2 with closed-form 3×3 cofactors,
    several times faster than a batched SVD (entries as nine contiguous rows: half
    the time of strided (n, 3, 3) slices); the few matrices whose polar factor is a
    reflection (det S < 0) or that are singular fall back to the SVD with the
    smallest singular direction flipped.
    """
    X = S / np.maximum(np.linalg.norm(S, axis=(1, 2), keepdims=True), 1e-300)
    x = np.ascontiguousarray(X.reshape(-1, 9).T)
    for _ in range(iterations):
        C = _cofactors(x)
        det = x[0] * C[0] + x[1] * C[1] + x[2] * C[2]
        bad = np.abs(det) < 1e-12
        det[bad] = 1.0
        gamma = np.abs(det) ** (-1.0 / 3.0)
        x = 0.5 * (gamma * x + C / (gamma * det))
    det = x[0] * (x[4] * x[8] - x[5] * x[7]) - x[1] * (x[3] * x[8] - x[5] * x[6]) + x[2] * (x[3] * x[7] - x[4] * x[6])
    X = x.T.reshape(-1, 3, 3)
    odd = (det < 0.5) | ~np.isfinite(x).all(axis=0)
    if odd.any():
        U, _, Wt = np.linalg.svd(S[odd])
        flip = np.linalg.det(U @ Wt) < 0
        U[flip, :, 2] *= -1
        X[odd] = U @ Wt
    return X


def fit_rotations(step: ArapStep, V: np.ndarray, ref_first: np.ndarray, ref_second: np.ndarray) -> np.ndarray:
    """(n, 3, 3) per-vertex rotation that best maps the reference spokes onto V's spokes.

    ref_first, ref_second (e, 3): the reference of every edge vector v_i − v_j as
    seen from its first and from its second vertex.
    """
    i, j = step.edges[:, 0], step.edges[:, 1]
    d = (step.weights[:, None] * (V[i] - V[j]))[:, :, None]
    S = step.first @ (d * ref_first[:, None, :]).reshape(-1, 9) + step.second @ (d * ref_second[:, None, :]).reshape(-1, 9)
    return polar_rotations(S.reshape(-1, 3, 3))


def rotated_spokes(step: ArapStep, R: np.ndarray, ref_first: np.ndarray,
                   ref_second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e, 3) twice: every edge's reference turned by the rotation of its first and of its second vertex,
    what both the energy and the global step compare the edge vectors with."""
    i, j = step.edges[:, 0], step.edges[:, 1]
    return np.einsum("eab,eb->ea", R[i], ref_first), np.einsum("eab,eb->ea", R[j], ref_second)


SOLVE_BLOCK = 64  # pair columns back-solved per call: bounds the dense right-hand side and its solution to n × 64
# The store's precision: its columns enter the step only through the Woodbury correction, of which float32's
# relative 6e-8 leaves a few µm (every quality figure of the cases the same), and it is the worker's largest
# array (n × pairs: 0.44 GB in float64 at 55k vertices and 998 pairs).
STORE_DTYPE = np.float32


@dataclass
class PairSprings:
    """Contact pairs held in the global step.

    pairs (c, n) sparse: row k is e_i − Σ b e_f (vertex i of pair k less the
    barycentric point it touched); weight: w of every pair, relative to the ARAP
    energy's; reach: the distance within which a pair is free; solve: the
    factorised L + αI; store (n, c) column-major, STORE_DTYPE: the columns of
    M = (L + αI)⁻¹ Cᵀ found so far, in the order they were needed (pair k's in
    column slot[k], −1 while not solved), the first ``count`` of them filled (a
    warm animation frame needs few); gram (c, c) column-major: C M, its column k
    filled once pair k's column of M is.
    """
    pairs: sp.csr_matrix
    weight: float
    reach: float
    solve: object
    store: np.ndarray
    slot: np.ndarray
    gram: np.ndarray
    count: int = 0

    def solved(self) -> np.ndarray:
        """(n, count) the filled columns of the store, a view: every product with M_S reads them in place."""
        return self.store[:, :self.count]

    def solve_columns(self, S: np.ndarray) -> None:
        """Back-solve the columns of M of the pairs S (s,) not solved yet, SOLVE_BLOCK at a time, into the store."""
        new = S[self.slot[S] < 0]
        for start in range(0, len(new), SOLVE_BLOCK):
            block = new[start:start + SOLVE_BLOCK]
            columns = slice(self.count, self.count + len(block))
            solved = self.solve(self.pairs[block].T.toarray()).reshape(len(self.store), len(block))
            self.store[:, columns] = solved
            self.gram[:, block] = self.pairs @ solved
            self.slot[block] = np.arange(columns.start, columns.stop)
            self.count = columns.stop

    def active(self, V: np.ndarray) -> "ActiveSprings":
        """The pairs further than ``reach`` at V, each held to its difference shortened to ``reach``."""
        d = self.pairs @ V
        length = np.linalg.norm(d, axis=1)
        far = np.flatnonzero(length > self.reach)
        self.solve_columns(far)
        coupling = self.gram[np.ix_(far, far)]
        return ActiveSprings(self, far, d[far] * (self.reach / length[far])[:, None], coupling,
                             np.linalg.inv(np.eye(len(far)) / self.weight + coupling))


@dataclass(frozen=True)
class ActiveSprings:
    """The pairs of ``springs`` held in one step: far (s,) their rows, targets (s, 3), coupling (s, s) C_S M_S,
    inverse (s, s) of I/w + C_S M_S (the Woodbury capacitance). M_S is never gathered (n × s, as large as the
    store itself): its products are those of the store's filled columns with the rows of the pairs S, zero
    elsewhere, and each step takes one (constrained_step)."""
    springs: PairSprings
    far: np.ndarray
    targets: np.ndarray
    coupling: np.ndarray
    inverse: np.ndarray

    def solved_times(self, X: np.ndarray) -> np.ndarray:
        """(n, m) M_S X for X (s, m), in float64 (the product in the store's precision: no float64 copy of it)."""
        store = self.springs.solved()
        padded = np.zeros((self.springs.count, X.shape[1]), store.dtype)
        padded[self.springs.slot[self.far]] = X
        return (store @ padded).astype(float)


def pair_springs(step: ArapStep, vertex: np.ndarray, faces: np.ndarray, bary: np.ndarray, weight: float,
                 reach: float) -> PairSprings | None:
    """The springs of c contact pairs of the mesh of ``step``: vertex (c,) touching the point of barycentric
    coordinates bary (c, 3) on faces (c, 3); None for a ``weight`` of 0 (a spring's stiffness is its inverse, and
    springs that pull nothing are none)."""
    if weight <= 0:
        return None
    c, n = len(vertex), step.first.shape[0]
    rows = np.repeat(np.arange(c), 4)
    cols = np.column_stack([vertex, faces]).ravel()
    vals = np.column_stack([np.ones(c), -bary]).ravel()
    # zero-filled lazily, column-major, the store filled from the front: only the columns of pairs that go
    # beyond reach take memory (10 of hands_on_hips_thin_to_big's 212, all 259 of big_to_thin's)
    return PairSprings(sp.csr_matrix((vals, (rows, cols)), shape=(c, n)), weight, reach, step.solve,
                       np.zeros((n, c), STORE_DTYPE, order="F"), np.full(c, -1), np.zeros((c, c), order="F"))


def apply_arap_step(step: ArapStep, spokes: tuple[np.ndarray, np.ndarray], proximal: np.ndarray) -> np.ndarray:
    """(n, 3) argmin_V E_arap(V; R) + α |V − proximal|² (the global step), R given by its rotated spokes."""
    b = step.signed @ ((0.5 * step.weights)[:, None] * (spokes[0] + spokes[1])) + step.alpha * proximal
    return step.solve(b)


def pose_residual_references(step: ArapStep, source_rest: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spoke references e_target + (R_iᵀ e_pose − e_rest): the target's edges plus the pose's own
    non-rigid deformation of the source (R_i: the source's local rotation from rest to pose).

    With the source's rest shape as target they reproduce the pose exactly.
    """
    i, j = step.edges[:, 0], step.edges[:, 1]
    rest, posed = source_rest[i] - source_rest[j], pose[i] - pose[j]
    R = fit_rotations(step, pose, rest, rest)
    return (step.target + np.einsum("eba,eb->ea", R[i], posed) - rest,
            step.target + np.einsum("eba,eb->ea", R[j], posed) - rest)


@dataclass(frozen=True)
class VolumeConstraint:
    """The linearised part-volume constraint of the global step.

    gradients (3n, k) ∂V_P/∂x flattened per vertex (x, y, z); solved (3n, k)
    = (L + αI)⁻¹ gradients per coordinate; gram (k, k) = Gᵀ Z; schur (k, k) = (Gᵀ Z)⁻¹.
    """
    gradients: np.ndarray
    solved: np.ndarray
    gram: np.ndarray
    schur: np.ndarray


def volume_constraint(step: ArapStep, G: np.ndarray) -> VolumeConstraint:
    """Factor the constraint of the volume gradients G (n, 3, k): 3k back-solves."""
    n, _, k = G.shape
    # (L + αI) acts on each coordinate alike, so every (coordinate, part) column is one right-hand
    # side, and the factor solves them together (a quarter of the time of one call per column).
    Z = step.solve(G.reshape(n, 3 * k)).reshape(3 * n, k)
    Gf = G.reshape(3 * n, k)
    gram = Gf.T @ Z
    return VolumeConstraint(gradients=Gf, solved=Z, gram=gram, schur=np.linalg.inv(gram + 1e-18 * np.eye(k)))


def constrained_step(x: np.ndarray, V: np.ndarray, c: VolumeConstraint, gap: np.ndarray,
                     active: ActiveSprings | None = None, coupled: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) the global step from V (n, 3) with the linearised volumes changed by ``gap`` (k,), and with the
    ``active`` springs held, from x = A⁻¹ b (n, 3) of the step without either (apply_arap_step).

    The minimiser of the step's quadratic subject to Σ G_P·(x − V) = gap_P for every part: Lagrange
    multipliers λ = (GᵀZ)⁻¹ (gap − Gᵀ(x − V)), the result x + Zλ. The springs make the system A + w C_Sᵀ C_S,
    whose inverse is A⁻¹ − M_S K⁻¹ C_S A⁻¹ (Woodbury, K the capacitance): x becomes x + M_S u, Z becomes
    Z − M_S K⁻¹ C_S Z, and the result x + Zλ + M_S (u − K⁻¹ C_S Zλ), one product with M_S. What Gᵀ needs of
    M_S is (C_S Z)ᵀ (G_aᵀ M_S = (A⁻¹ G_a)ᵀ C_Sᵀ for the symmetric A), which ``coupled`` (spring_volume) holds.
    """
    if active is None or not len(active.far):
        lam = c.schur @ (gap - c.gradients.T @ (x - V).reshape(-1))
        return x + (c.solved @ lam).reshape(x.shape)
    w, d, far, K_inv = active.springs.weight, active.targets, active.far, active.inverse
    u = w * d - K_inv @ (active.springs.pairs[far] @ x + w * (active.coupling @ d))  # the springs' pull
    CZ = [Z_a[far] for Z_a in coupled]  # (s, k) C_S Z_a of every coordinate a
    GZ = c.gram - sum(CZ_a.T @ K_inv @ CZ_a for CZ_a in CZ)
    Gy = c.gradients.T @ (x - V).reshape(-1) + sum(CZ_a.T @ u[:, a] for a, CZ_a in enumerate(CZ))
    lam = np.linalg.solve(GZ + 1e-18 * np.eye(len(gap)), gap - Gy)
    CZ_lam = np.column_stack([CZ_a @ lam for CZ_a in CZ])  # (s, 3) C_S (Zλ)
    return x + (c.solved @ lam).reshape(x.shape) + active.solved_times(u - K_inv @ CZ_lam)


def spring_volume(c: VolumeConstraint, springs: PairSprings) -> np.ndarray:
    """(3, c, k) C Z_a for every coordinate a: what constrained_step needs of the constraint ``c`` with
    ``springs`` besides their columns of M."""
    n, k = springs.pairs.shape[1], c.solved.shape[1]
    Z = c.solved.reshape(n, 3, k)
    return np.stack([springs.pairs @ Z[:, a] for a in range(3)])


@dataclass
class ArapShape:
    """The ARAP shape term with the interface of solver.terms.shape.LaplacianShape.

    ref_first, ref_second (e, 3): the spoke references of the pose being solved
    (see ``for_pose``); constraint: the volume constraint's state, refreshed
    every VOLUME_REFRESH steps from ``volume_gradients``; springs: the pose's
    contact pairs held in the global step (None: none).
    """
    data: ArapStep
    weight: float
    volume_gradients: object
    source_rest: np.ndarray
    offsets: str
    ref_first: np.ndarray | None = None
    ref_second: np.ndarray | None = None
    constraint: VolumeConstraint | None = None
    steps: int = 0
    springs: PairSprings | None = None
    coupled: np.ndarray | None = None

    def for_pose(self, pose: np.ndarray, previous: "ArapShape | None" = None,
                 springs: PairSprings | None = None) -> "ArapShape":
        """A fresh term for solving ``pose`` (n, 3): the factorisation is shared, the rest is not.

        offsets 'target': every spoke's reference is the target's edge;
        'delta': the target's edge plus the pose's own deformation of the source.
        previous: the term that solved the frame before (a warm start): its volume
        constraint serves until its next refresh is due, as it would have in a
        longer solve of that frame (a refresh is 3k back-solves, a tenth of a
        warm animation frame). springs: the pose's contact pairs to hold in the
        global step (see pair_springs).
        """
        if self.offsets == "delta":
            first, second = pose_residual_references(self.data, self.source_rest, pose)
        else:
            first = second = self.data.target
        carried = {} if previous is None else {"constraint": previous.constraint, "steps": previous.steps}
        return ArapShape(data=self.data, weight=self.weight, volume_gradients=self.volume_gradients,
                         source_rest=self.source_rest, offsets=self.offsets, ref_first=first, ref_second=second,
                         springs=springs, **carried)

    def prepare(self, V: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """The spokes turned by the best local rotations at V (what the next step needs) and E_arap at V with
        them (local_step_spokes)."""
        return local_step_spokes(self.data.edges, self.data.weights, V, self.ref_first, self.ref_second)

    def energy(self, V: np.ndarray, local: tuple[np.ndarray, np.ndarray, float]) -> float:
        """γ_shape · E_arap at the V that ``local`` was prepared at (the proximal α already carries 1/γ_shape
        in the solve)."""
        return self.weight * local[2]

    def step(self, V: np.ndarray, local: tuple[np.ndarray, np.ndarray, float], epsilon: float, volume) -> np.ndarray:
        """Global solve that also closes ε·γ_vol of every part's volume gap (γ_vol ≤ 1 per step)."""
        if self.steps % VOLUME_REFRESH == 0:
            self.constraint = volume_constraint(self.data, self.volume_gradients(V))
            self.coupled = None
        if self.springs is not None and self.coupled is None:
            self.coupled = spring_volume(self.constraint, self.springs)
        self.steps += 1
        active = None if self.springs is None else self.springs.active(V)
        x = apply_arap_step(self.data, local[:2], V)
        gap = min(epsilon * volume.weight, 1.0) * (volume.target - volume.current)
        return constrained_step(x, V, self.constraint, gap, active, self.coupled)


def arap_shape(source_rest: np.ndarray, target_rest: np.ndarray, F: np.ndarray, bridges: np.ndarray,
               volume_gradients, alpha: float, weight: float, offsets: str) -> ArapShape:
    """ARAP towards target_rest; a larger γ_shape (weight) means a weaker proximal pull α/γ_shape.

    volume_gradients: V -> (n, 3, k) gradients of the part volumes.
    """
    data = arap_step(target_rest, F, bridges, alpha / max(weight, 1e-300))
    return ArapShape(data=data, weight=weight, volume_gradients=volume_gradients, source_rest=source_rest,
                     offsets=offsets)
