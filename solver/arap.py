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
"""
from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import factorized

VOLUME_REFRESH = 5  # steps between recomputations of Z = (L + αI)⁻¹ G


@dataclass(frozen=True)
class ArapStep:
    """Template data of the ARAP step.

    edges (e, 2); weights (e,) clamped cotangent weights (mean 1); reference (e, 3)
    edge vectors of target_rest; incidence (n, e) sparse, +1 at both ends of every
    edge (sums per-edge terms onto vertices); signed (n, e) sparse, +1 at the first
    end and −1 at the second; solve: the factorised (L + αI).
    """
    edges: np.ndarray
    weights: np.ndarray
    reference: np.ndarray
    incidence: sp.csr_matrix
    signed: sp.csr_matrix
    alpha: float
    solve: object


def arap_step(reference_vertices: np.ndarray, F: np.ndarray, alpha: float) -> ArapStep:
    """Factorise the global step of ARAP towards ``reference_vertices`` (n, 3) with proximal weight α.

    Cotangent weights are clamped at a small positive value so obtuse triangles
    cannot make the system indefinite, and normalised to mean 1.
    """
    n = len(reference_vertices)
    C = -igl.cotmatrix(reference_vertices, F).tocoo()
    upper = C.row < C.col
    i, j, w = C.row[upper], C.col[upper], C.data[upper]
    w = np.maximum(w, 1e-2 * np.abs(w).mean())
    w = w / w.mean()
    e = np.arange(len(i))
    incidence = sp.csr_matrix((np.ones(2 * len(i)), (np.concatenate([i, j]), np.concatenate([e, e]))),
                              shape=(n, len(i)))
    signed = sp.csr_matrix((np.concatenate([np.ones(len(i)), -np.ones(len(i))]),
                            (np.concatenate([i, j]), np.concatenate([e, e]))), shape=(n, len(i)))
    L = signed @ sp.diags(w) @ signed.T
    A = (L + alpha * sp.identity(n)).tocsc()
    return ArapStep(edges=np.column_stack([i, j]).astype(np.int64), weights=w,
                    reference=reference_vertices[i] - reference_vertices[j],
                    incidence=incidence, signed=signed, alpha=alpha, solve=factorized(A))


def polar_rotations(S: np.ndarray, iterations: int = 6) -> np.ndarray:
    """(n, 3, 3) rotation nearest to each S (n, 3, 3): the orthogonal polar factor.

    Scaled Newton iteration X ← (γX + (γX)^-T)/2 with closed-form 3×3 cofactors,
    several times faster than a batched SVD; the few matrices whose polar factor
    is a reflection (det S < 0) or that are singular fall back to the SVD with
    the smallest singular direction flipped.
    """
    X = S / np.maximum(np.linalg.norm(S, axis=(1, 2), keepdims=True), 1e-300)
    for _ in range(iterations):
        C = np.stack([np.cross(X[:, 1], X[:, 2]), np.cross(X[:, 2], X[:, 0]), np.cross(X[:, 0], X[:, 1])], axis=1)
        det = np.einsum("ij,ij->i", X[:, 0], C[:, 0])
        bad = np.abs(det) < 1e-12
        det[bad] = 1.0
        gamma = np.abs(det) ** (-1.0 / 3.0)
        X = 0.5 * (gamma[:, None, None] * X + C / (gamma * det)[:, None, None])
    odd = (np.linalg.det(X) < 0.5) | ~np.isfinite(X).all(axis=(1, 2))
    if odd.any():
        U, _, Wt = np.linalg.svd(S[odd])
        flip = np.linalg.det(U @ Wt) < 0
        U[flip, :, 2] *= -1
        X[odd] = U @ Wt
    return X


def fit_rotations(step: ArapStep, V: np.ndarray) -> np.ndarray:
    """(n, 3, 3) per-vertex rotation that best maps the reference spokes onto V's spokes."""
    i, j = step.edges[:, 0], step.edges[:, 1]
    cov = (step.weights[:, None] * (V[i] - V[j]))[:, :, None] * step.reference[:, None, :]
    return polar_rotations((step.incidence @ cov.reshape(-1, 9)).reshape(-1, 3, 3))


def arap_energy(step: ArapStep, V: np.ndarray, R: np.ndarray) -> float:
    """E_arap at V with rotations R (n, 3, 3), both spokes of every edge."""
    i, j = step.edges[:, 0], step.edges[:, 1]
    d = V[i] - V[j]
    ri = np.einsum("eab,eb->ea", R[i], step.reference)
    rj = np.einsum("eab,eb->ea", R[j], step.reference)
    return float(np.sum(step.weights * (np.sum((d - ri) ** 2, 1) + np.sum((d - rj) ** 2, 1))) / 2)


def apply_arap_step(step: ArapStep, R: np.ndarray, proximal: np.ndarray) -> np.ndarray:
    """(n, 3) argmin_V E_arap(V; R) + α |V − proximal|² (the global step)."""
    i, j = step.edges[:, 0], step.edges[:, 1]
    ref = (0.5 * step.weights)[:, None] * step.reference
    b = step.signed @ np.einsum("eab,eb->ea", R[i] + R[j], ref) + step.alpha * proximal
    return np.column_stack([step.solve(b[:, k]) for k in range(3)])


def solve_columns(step: ArapStep, B: np.ndarray) -> np.ndarray:
    """(n, c) (L + αI)⁻¹ B for a dense (n, c) right-hand side."""
    return np.column_stack([step.solve(B[:, k]) for k in range(B.shape[1])])


def volume_constrained(y: np.ndarray, G: np.ndarray, Z: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """(n, 3) the displacement y corrected so that the linearised volumes change by ``gap`` (k,).

    G (n, 3, k) volume gradients and Z = (L + αI)⁻¹ G, per coordinate: the
    minimiser of the step's quadratic subject to Σ G_P·x = gap_P for every part.
    """
    n, _, k = G.shape
    Gf, Zf = G.reshape(3 * n, k), Z.reshape(3 * n, k)
    lam = np.linalg.solve(Gf.T @ Zf + 1e-18 * np.eye(k), gap - Gf.T @ y.reshape(-1))
    return y + (Zf @ lam).reshape(n, 3)


@dataclass
class ArapShape:
    """The ARAP shape term with the interface of solver.shape.LaplacianShape.

    gradients (n, 3, k) and their solves (n, 3, k) are the volume constraint's
    state, refreshed every VOLUME_REFRESH steps by ``volume_gradients``.
    """
    data: ArapStep
    weight: float
    volume_gradients: object
    gradients: np.ndarray | None = None
    solved: np.ndarray | None = None
    steps: int = 0

    def for_pose(self, pose: np.ndarray) -> "ArapShape":
        """A fresh term for one solve: the factorisation is shared, the volume state is not."""
        return ArapShape(data=self.data, weight=self.weight, volume_gradients=self.volume_gradients)

    def prepare(self, V: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """The best local rotations at V."""
        return fit_rotations(self.data, V)

    def energy(self, V: np.ndarray, rotations: np.ndarray) -> float:
        """γ_shape · E_arap (the proximal α already carries 1/γ_shape in the solve)."""
        return self.weight * arap_energy(self.data, V, rotations)

    def step(self, V: np.ndarray, rotations: np.ndarray, epsilon: float, volume) -> np.ndarray:
        """Global solve that also closes ε·γ_vol of every part's volume gap (γ_vol ≤ 1 per step)."""
        if self.steps % VOLUME_REFRESH == 0:
            G = self.volume_gradients(V)
            n, _, k = G.shape
            # (L + αI) acts on each coordinate alike, so every (coordinate, part) column is one solve.
            Z = solve_columns(self.data, G.reshape(n, 3 * k)).reshape(n, 3, k)
            self.gradients, self.solved = G, Z
        self.steps += 1
        y = apply_arap_step(self.data, rotations, V) - V
        gap = min(epsilon * volume.weight, 1.0) * (volume.target - volume.current)
        return V + volume_constrained(y, self.gradients, self.solved, gap)


def arap_shape(target_rest: np.ndarray, F: np.ndarray, volume_gradients, alpha: float, weight: float) -> ArapShape:
    """ARAP towards target_rest; a larger γ_shape (weight) means a weaker proximal pull α/γ_shape.

    volume_gradients: V -> (n, 3, k) gradients of the part volumes.
    """
    data = arap_step(target_rest, F, alpha / max(weight, 1e-300))
    return ArapShape(data=data, weight=weight, volume_gradients=volume_gradients)
