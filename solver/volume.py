"""The volume term: per-part volumes of the fan-closed parts and the volume step."""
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
