"""The volume term: per-part volumes of the fan-closed parts and the volume step.

The volumes and their gradients are sums over every closed face, taken once an iteration and at every
volume refresh: compiled (numba), one pass over the faces with no (T, 3, 3) temporaries (a tenth of a
contact solve's time in numpy); the tests hold them to numpy's sums of the same tetrahedra.
"""
from dataclasses import dataclass

import numba
import numpy as np
from numba import float64, int64

from solver.segmentation import PartGeometry


def part_volumes(V: np.ndarray, geo: PartGeometry, n_parts: int) -> np.ndarray:
    """(k,) signed volume of every closed part (sum of tetrahedra against the origin).

    The closure makes each part watertight, so the origin does not matter.
    """
    return _part_volumes(np.ascontiguousarray(geo.extended(V), dtype=np.float64), geo.closed_faces,
                         geo.closed_part, n_parts)


@numba.njit((float64[:, ::1], int64[:, ::1], int64[::1], int64), cache=True)
def _part_volumes(X, faces, part, n_parts):
    volumes = np.zeros(n_parts)
    for f in range(len(faces)):
        a, b, c = X[faces[f, 0]], X[faces[f, 1]], X[faces[f, 2]]
        volumes[part[f]] += (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
                             + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6.0
    return volumes


def part_areas(V: np.ndarray, geo: PartGeometry, n_parts: int) -> np.ndarray:
    """(k,) area of every part's own mesh faces (caps excluded)."""
    faces = geo.closed_faces[~geo.closed_is_cap]
    T = V[faces]
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    return np.bincount(geo.closed_part[~geo.closed_is_cap], weights=area, minlength=n_parts)


def volume_energy(volumes: np.ndarray, target: np.ndarray) -> float:
    """E_vol = Σ_P (V_P − V_P^target)²."""
    return float(np.sum((volumes - target) ** 2))


def volume_direction(normals: np.ndarray, labels: np.ndarray, volumes: np.ndarray, target: np.ndarray,
                     areas: np.ndarray) -> np.ndarray:
    """(n, 3) d_v: the normal offset (V^target − V_P) / area_P that closes each part's volume gap.

    The paper's n·(V^target − V_P) mixes m³ with m; dividing by the part's area
    makes the step a length, so the result does not depend on the units.
    """
    offset = (target - volumes) / np.maximum(areas, 1e-300)
    return normals * offset[labels][:, None]


@dataclass(frozen=True)
class VolumeGap:
    """What a shape step needs to close the volume gap: per-part volumes (k,) now and of the
    target, the mesh (vertices (n, 3) and its parts), vertex labels (n,), γ_vol."""
    current: np.ndarray
    target: np.ndarray
    vertices: np.ndarray
    geometry: PartGeometry
    labels: np.ndarray
    weight: float

    def direction(self, normals: np.ndarray) -> np.ndarray:
        """(n, 3) γ_vol · d_v along the unit vertex normals (n, 3) (the part areas only the explicit step needs
        are computed here)."""
        areas = part_areas(self.vertices, self.geometry, len(self.current))
        return self.weight * volume_direction(normals, self.labels, self.current, self.target, areas)


def part_volume_gradients(V: np.ndarray, geo: PartGeometry, n_parts: int) -> np.ndarray:
    """(n, 3, k) exact ∂V_P/∂v of every closed part's volume; caps pass theirs to their loop vertices."""
    X = np.ascontiguousarray(geo.extended(V), dtype=np.float64)
    grad = _part_volume_gradients(X, geo.closed_faces, geo.closed_part, n_parts)
    n = len(V)
    cap = grad[n:].reshape(len(X) - n, 3 * n_parts)  # no loop at all (a character of closed shells): (0, 3k)
    return grad[:n] + (geo.loop_average.T @ cap).reshape(n, 3, n_parts)


@numba.njit((float64[:, ::1], int64[:, ::1], int64[::1], int64), cache=True)
def _part_volume_gradients(X, faces, part, n_parts):
    """(N, 3, k) ∂V_P/∂x of the N extended vertices: ∂(a·(b×c))/∂a = b×c for every corner a of every face."""
    grad = np.zeros((len(X), 3, n_parts))
    for f in range(len(faces)):
        p = part[f]
        for corner in range(3):
            a, b, c = faces[f, corner], faces[f, (corner + 1) % 3], faces[f, (corner + 2) % 3]
            grad[a, 0, p] += (X[b, 1] * X[c, 2] - X[b, 2] * X[c, 1]) / 6.0
            grad[a, 1, p] += (X[b, 2] * X[c, 0] - X[b, 0] * X[c, 2]) / 6.0
            grad[a, 2, p] += (X[b, 0] * X[c, 1] - X[b, 1] * X[c, 0]) / 6.0
    return grad
