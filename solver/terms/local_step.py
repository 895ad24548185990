"""ARAP's local step compiled: every vertex's best rotation, the edges' references turned by it, and the
energy they give.

The same computation as solver.terms.arap's fit_rotations and rotated_spokes (numpy, the reference the
tests hold this to), in one pass per vertex and per edge instead of (e, 3, 3) temporaries: the local step
was a fifth of a contact solve's time in numpy, and the energy, a pass of its own over the edges, 6 %.
"""
import numba
import numpy as np
from numba import float64, int64

_ROWS, _EDGES = float64[:, ::1], int64[:, ::1]


def local_step_spokes(edges: np.ndarray, weights: np.ndarray, V: np.ndarray, ref_first: np.ndarray,
                      ref_second: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(e, 3) twice: the references ref_first, ref_second (e, 3) of every edge (i, j) of ``edges`` (e, 2)
    turned by the rotation of vertex i and of vertex j that best maps the references onto V's (n, 3) edge
    vectors (weights (e,)): rotated_spokes(step, fit_rotations(step, V, ...), ...); and E_arap at V with
    them, Σ_edges w (|d − r_i|² + |d − r_j|²) / 2, d = v_i − v_j."""
    return _local_step(np.ascontiguousarray(edges, dtype=np.int64), np.ascontiguousarray(weights, dtype=np.float64),
                       np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(ref_first, dtype=np.float64),
                       np.ascontiguousarray(ref_second, dtype=np.float64))


@numba.njit
def _polar_rotations(S, iterations):
    """(n, 9) the rotation nearest to each 3×3 S (n, 9), row-major: arap.polar_rotations in scalars. The
    iterations go over all the matrices in turn, not each matrix's to the end, so that the processor overlaps
    the independent matrices' long chains of divisions and cube roots (1.5× faster)."""
    n = len(S)
    X = np.empty((n, 9))
    for v in range(n):
        norm = 0.0
        for q in range(9):
            norm += S[v, q] * S[v, q]
        scale = 1.0 / max(np.sqrt(norm), 1e-300)
        for q in range(9):
            X[v, q] = S[v, q] * scale
    for _ in range(iterations):
        for v in range(n):
            a0, a1, a2, b0, b1, b2, c0, c1, c2 = X[v, 0], X[v, 1], X[v, 2], X[v, 3], X[v, 4], X[v, 5], X[v, 6], \
                X[v, 7], X[v, 8]
            k0, k1, k2 = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0  # cofactors: det · x^-T
            k3, k4, k5 = c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0
            k6, k7, k8 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            det = a0 * k0 + a1 * k1 + a2 * k2
            if abs(det) < 1e-12:
                det = 1.0
            g = 1.0 / np.cbrt(abs(det))
            h = 1.0 / (g * det)
            X[v, 0], X[v, 1], X[v, 2] = 0.5 * (g * a0 + k0 * h), 0.5 * (g * a1 + k1 * h), 0.5 * (g * a2 + k2 * h)
            X[v, 3], X[v, 4], X[v, 5] = 0.5 * (g * b0 + k3 * h), 0.5 * (g * b1 + k4 * h), 0.5 * (g * b2 + k5 * h)
            X[v, 6], X[v, 7], X[v, 8] = 0.5 * (g * c0 + k6 * h), 0.5 * (g * c1 + k7 * h), 0.5 * (g * c2 + k8 * h)
    for v in range(n):  # a reflection or a singular S did not converge to a rotation: the SVD's, flipped
        a0, a1, a2, b0, b1, b2, c0, c1, c2 = X[v, 0], X[v, 1], X[v, 2], X[v, 3], X[v, 4], X[v, 5], X[v, 6], \
            X[v, 7], X[v, 8]
        det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
        if det < 0.5 or not np.isfinite(a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2):
            _svd_rotation(S[v], X[v])
    return X


@numba.njit
def _svd_rotation(S, out):
    """The rotation nearest to the 3×3 S (9,), row-major, into out (9,), from its SVD S = U Σ Wᵀ: U Wᵀ with the
    direction of the smallest singular value flipped where det(U Wᵀ) < 0, the numpy path's fallback. That is
    u₁w₁ᵀ + u₂w₂ᵀ + (u₁ × u₂)(w₁ × w₂)ᵀ of the two largest singular pairs, which holds for a singular S too (a
    flat neighbourhood: an eighth of a subdivided mesh's vertices). The w are the eigenvectors of SᵀS by
    cyclic Jacobi rotations (Numerical Recipes' updates), in place: a LAPACK call for one 3×3 matrix costs
    more than the whole Newton iteration."""
    A, W = np.zeros((3, 3)), np.eye(3)
    for a in range(3):
        for b in range(3):
            A[a, b] = S[a] * S[b] + S[3 + a] * S[3 + b] + S[6 + a] * S[6 + b]
    scale = A[0, 0] + A[1, 1] + A[2, 2]
    for _ in range(12):
        if A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2 <= 1e-32 * scale * scale:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if A[p, q] == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * A[p, q])
            t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
            t = -t if theta < 0.0 else t
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            A[p, p] -= t * A[p, q]
            A[q, q] += t * A[p, q]
            A[p, q] = A[q, p] = 0.0
            r = 3 - p - q
            arp, arq = A[r, p], A[r, q]
            A[r, p] = A[p, r] = c * arp - s * arq
            A[r, q] = A[q, r] = s * arp + c * arq
            for k in range(3):
                wkp, wkq = W[k, p], W[k, q]
                W[k, p], W[k, q] = c * wkp - s * wkq, s * wkp + c * wkq
    first = 0 if A[0, 0] >= A[1, 1] and A[0, 0] >= A[2, 2] else (1 if A[1, 1] >= A[2, 2] else 2)
    rest = (1, 2) if first == 0 else ((0, 2) if first == 1 else (0, 1))
    second = rest[0] if A[rest[0], rest[0]] >= A[rest[1], rest[1]] else rest[1]
    w1, w2 = W[:, first], W[:, second]
    u1, u2 = np.empty(3), np.empty(3)
    for a in range(3):
        u1[a] = S[3 * a] * w1[0] + S[3 * a + 1] * w1[1] + S[3 * a + 2] * w1[2]
        u2[a] = S[3 * a] * w2[0] + S[3 * a + 1] * w2[1] + S[3 * a + 2] * w2[2]
    u1 /= max(np.sqrt(np.sum(u1 * u1)), 1e-300)
    u2 -= np.sum(u1 * u2) * u1
    norm = np.sqrt(np.sum(u2 * u2))
    if norm < 1e-12 * np.sqrt(max(scale, 1e-300)):  # S of rank one: any direction across u₁ will do
        u2[0], u2[1], u2[2] = (0.0, -u1[2], u1[1]) if abs(u1[0]) < 0.9 else (u1[2], 0.0, -u1[0])
        norm = np.sqrt(np.sum(u2 * u2))
    u2 /= norm
    u3 = np.cross(u1, u2)
    w3 = np.cross(w1, w2)
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = u1[a] * w1[b] + u2[a] * w2[b] + u3[a] * w3[b]


@numba.njit((_EDGES, float64[::1], _ROWS, _ROWS, _ROWS), cache=True)
def _local_step(edges, weights, V, ref_first, ref_second):
    n, e = len(V), len(edges)
    S = np.zeros((n, 9))
    for k in range(e):
        i, j = edges[k, 0], edges[k, 1]
        for a in range(3):
            d = weights[k] * (V[i, a] - V[j, a])
            for b in range(3):
                S[i, 3 * a + b] += d * ref_first[k, b]
                S[j, 3 * a + b] += d * ref_second[k, b]
    R = _polar_rotations(S, 6)
    first, second, energy = np.empty((e, 3)), np.empty((e, 3)), 0.0
    for k in range(e):
        i, j = edges[k, 0], edges[k, 1]
        residual = 0.0
        for a in range(3):
            first[k, a] = R[i, 3 * a] * ref_first[k, 0] + R[i, 3 * a + 1] * ref_first[k, 1] + R[i, 3 * a + 2] * ref_first[k, 2]
            second[k, a] = R[j, 3 * a] * ref_second[k, 0] + R[j, 3 * a + 1] * ref_second[k, 1] + R[j, 3 * a + 2] * ref_second[k, 2]
            d = V[i, a] - V[j, a]
            residual += (d - first[k, a]) ** 2 + (d - second[k, a]) ** 2
        energy += weights[k] * residual
    return first, second, energy / 2
