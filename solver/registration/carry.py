"""Carrying a deformation of one mesh onto the vertices of another that lies on its surface.

A target of another topology is solved on the template fitted to it
(solver.registration.template_fit); the result goes back onto the target's own
vertices: each target vertex keeps its place on the fitted template (the
closest point: a face and barycentric coordinates) and its small offset from
it, in the face's own frame, both re-evaluated on the result's faces. At rest
this gives the target back exactly; posed, each vertex follows the triangle it
sits on, offset included (the fit's residual turns with the surface).
"""
from dataclasses import dataclass

import igl
import numpy as np


@dataclass
class CarryMap:
    """Where k points sit on a mesh with faces (m, 3): face (k,), barycentric coordinates bary (k, 3), and
    offset (k, 3): the point minus its closest point, in that face's frame (face_frames)."""
    face: np.ndarray
    bary: np.ndarray
    offset: np.ndarray


def face_frames(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3, 3) orthonormal frame of each face of (V (n, 3), F (m, 3)): rows first edge, in-plane
    perpendicular, unit normal."""
    e1 = V[F[:, 1]] - V[F[:, 0]]
    n = np.cross(e1, V[F[:, 2]] - V[F[:, 0]])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True) + 1e-300
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
    return np.stack([e1, np.cross(n, e1), n], axis=1)


def carry_map(V: np.ndarray, F: np.ndarray, points: np.ndarray) -> CarryMap:
    """The place of each of ``points`` (k, 3) on the mesh (V (n, 3), F (m, 3)): its closest point's face and
    barycentric coordinates, and the offset from it in that face's frame."""
    _, face, closest = igl.point_mesh_squared_distance(points, V, F)
    face = face.astype(np.int64)
    bary = igl.barycentric_coordinates(closest, *(V[F[face, k]] for k in range(3)))
    offset = np.einsum("kij,kj->ki", face_frames(V, F)[face], points - closest)
    return CarryMap(face, bary, offset)


def carried(V: np.ndarray, F: np.ndarray, where: CarryMap) -> np.ndarray:
    """(k, 3) the points of ``where`` re-evaluated on the mesh (V (n, 3), F (m, 3)): the same faces moved to V."""
    base = np.einsum("kj,kjd->kd", where.bary, V[F[where.face]])
    return base + np.einsum("kij,ki->kj", face_frames(V, F)[where.face], where.offset)
