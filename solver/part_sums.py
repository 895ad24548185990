"""Per-part sums of a mesh's vertices, compiled: the pose step's metrics and rigid fits take them several
times an iteration, and numpy's per-part loop (0.8 ms on 13.7k vertices) was 7 % of a contact solve."""
import numba
import numpy as np
from numba import float64, int64


def part_moments(X: np.ndarray, Y: np.ndarray, labels: np.ndarray, n_parts: int):
    """Per part: vertex count (k,), Σx (k, 3), Σy (k, 3) and Σ x yᵀ (k, 3, 3) of X, Y (n, 3), the part of
    vertex i being labels[i] (n,)."""
    count, sx, sy, sxy = _part_moments(np.ascontiguousarray(X, dtype=np.float64),
                                       np.ascontiguousarray(Y, dtype=np.float64),
                                       np.ascontiguousarray(labels, dtype=np.int64), n_parts)
    return count, sx, sy, sxy.reshape(n_parts, 3, 3)


@numba.njit((float64[:, ::1], float64[:, ::1], int64[::1], int64), cache=True)
def _part_moments(X, Y, labels, n_parts):
    count, sx, sy, sxy = np.zeros(n_parts), np.zeros((n_parts, 3)), np.zeros((n_parts, 3)), np.zeros((n_parts, 9))
    for i in range(len(labels)):
        p = labels[i]
        count[p] += 1.0
        for a in range(3):
            sx[p, a] += X[i, a]
            sy[p, a] += Y[i, a]
            for b in range(3):
                sxy[p, 3 * a + b] += X[i, a] * Y[i, b]
    return count, sx, sy, sxy
