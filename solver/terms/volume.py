"""The volume term: per-part volumes of the fan-closed parts and the volume step."""
from dataclasses import dataclass

import numpy as np

from solver.segmentation import PartGeometry


def part_volumes(V: np.ndarray, geo: PartGeometry, n_parts: int) -> np.ndarray:
    """(k,) signed volume of every closed part (sum of tetrahedra against the origin).

    The closure makes each part watertight, so the origin does not matter.
    """
    X = geo.extended(V)
    T = X[geo.closed_faces]
    det = np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])) / 6.0
    return np.bincount(geo.closed_part, weights=det, minlength=n_parts)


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
    target, the mesh (vertices (n, 3) and its parts), vertex labels (n,), unit normals (n, 3), γ_vol."""
    current: np.ndarray
    target: np.ndarray
    vertices: np.ndarray
    geometry: PartGeometry
    labels: np.ndarray
    normals: np.ndarray
    weight: float

    def direction(self) -> np.ndarray:
        """(n, 3) γ_vol · d_v (the part areas only the explicit step needs are computed here)."""
        areas = part_areas(self.vertices, self.geometry, len(self.current))
        return self.weight * volume_direction(self.normals, self.labels, self.current, self.target, areas)


def part_volume_gradients(V: np.ndarray, geo: PartGeometry, n_parts: int) -> np.ndarray:
    """(n, 3, k) exact ∂V_P/∂v of every closed part's volume; caps pass theirs to their loop vertices."""
    X = geo.extended(V)
    T = X[geo.closed_faces]
    n_ext = len(X)
    # ∂(a·(b×c))/∂a = b×c for every corner, summed into (vertex, coordinate, part) cells by one bincount:
    # the additions of np.add.at in the same order (corner by corner, faces in order), in half its time.
    contrib = np.concatenate([np.cross(T[:, (corner + 1) % 3], T[:, (corner + 2) % 3]) / 6.0 for corner in range(3)])
    cell = (geo.closed_faces.T.reshape(-1, 1) * 3 + np.arange(3)) * n_parts + np.tile(geo.closed_part, 3)[:, None]
    grad = np.bincount(cell.ravel(), weights=contrib.ravel(), minlength=n_ext * 3 * n_parts).reshape(n_ext, 3, n_parts)
    n = len(V)
    cap = grad[n:].reshape(n_ext - n, -1)
    return grad[:n] + (geo.loop_average.T @ cap).reshape(n, 3, n_parts)
