"""The shape term (Wuhrer et al. 2012): Laplacian offsets in local frames.

Every mesh shares the template's connectivity, so the uniform Laplacian and
the fixed neighbour that orients each frame are computed once for the template.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver.mesh import vertex_adjacency, vertex_normals


@dataclass(frozen=True)
class ShapeOperator:
    """Template data of the shape term.

    mean: (n, n) sparse, row i averages the one-ring neighbours of vertex i.
    neighbour: (n,) the fixed neighbour that orients f2 at each vertex, the
    same for every mesh.
    """
    faces: np.ndarray
    mean: sp.csr_matrix
    neighbour: np.ndarray


def shape_operator(F: np.ndarray, reference: np.ndarray) -> ShapeOperator:
    """Uniform neighbour-mean operator of the template faces F (m, 3) and its fixed neighbours.

    The fixed neighbour of a vertex is the one whose edge is most orthogonal to
    the normal on ``reference`` (n, 3), e.g. source_rest: a neighbour nearly along
    the normal gives an f2 that swings with tiny motions, and the explicit step
    then amplifies round-off (seen on the eyes).
    """
    n_vertices = len(reference)
    A = vertex_adjacency(F, n_vertices)
    A.sort_indices()
    deg = np.asarray(A.sum(1)).ravel()
    isolated = deg == 0
    rows = np.repeat(np.arange(n_vertices), np.diff(A.indptr))
    e = reference[A.indices] - reference[rows]
    normal = vertex_normals(reference, F)[rows]
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    tangential = np.linalg.norm(e - np.einsum("ij,ij->i", e, normal)[:, None] * normal, axis=1)
    best = np.full(n_vertices, -1.0)
    np.maximum.at(best, rows, tangential)
    # Near-ties go to the smallest index, so that round-off (a rotated copy of the inputs)
    # cannot change the choice.
    pick = np.flatnonzero(tangential >= best[rows] - 1e-6)
    neighbour = np.arange(n_vertices)
    neighbour[rows[pick][::-1]] = A.indices[pick][::-1]
    mean = sp.diags(np.where(isolated, 0.0, 1.0 / np.maximum(deg, 1))) @ A
    return ShapeOperator(faces=F, mean=mean.tocsr(), neighbour=neighbour)


def local_frames(V: np.ndarray, op: ShapeOperator, normals: np.ndarray | None = None) -> np.ndarray:
    """(n, 3, 3) frames: [:, 0] unit normal f1, [:, 1] fixed neighbour projected f2, [:, 2] f1 × f2."""
    f1 = vertex_normals(V, op.faces) if normals is None else normals
    e = V[op.neighbour] - V
    f2 = e - np.einsum("ij,ij->i", e, f1)[:, None] * f1
    f2 /= np.maximum(np.linalg.norm(f2, axis=1, keepdims=True), 1e-300)
    return np.stack([f1, f2, np.cross(f1, f2)], axis=1)


def laplacian_offsets(V: np.ndarray, op: ShapeOperator) -> np.ndarray:
    """(n, 3) Δv = mean(neighbours) − v."""
    return op.mean @ V - V


def encode_shape(V: np.ndarray, op: ShapeOperator) -> np.ndarray:
    """(n, 3) ω: Laplacian offsets expressed in the local frames of mesh V."""
    return np.einsum("ikj,ij->ik", local_frames(V, op), laplacian_offsets(V, op))


def desired_positions(V: np.ndarray, op: ShapeOperator, omega: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(n, 3) d(v) = mean(neighbours) − Σ_k ω_k f_k with the current ``frames``."""
    return op.mean @ V - np.einsum("ik,ikj->ij", omega, frames)


def shape_energy(V: np.ndarray, desired: np.ndarray) -> float:
    """E_shape = Σ |v − d(v)|²."""
    return float(np.sum((V - desired) ** 2))


@dataclass(frozen=True)
class LaplacianShape:
    """The paper's shape term (weight γ_shape) and its explicit step v + ε(γ_s(d(v) − v) + γ_v d_v).

    omega: the desired offsets; with 'delta' offsets the template holds
    ω_target − ω_source and ``for_pose`` adds the pose's own ω_pose.
    """
    op: ShapeOperator
    omega: np.ndarray
    weight: float
    add_pose_offsets: bool

    def for_pose(self, pose: np.ndarray, previous: "LaplacianShape | None" = None) -> "LaplacianShape":
        """The term for solving ``pose`` (n, 3); nothing carries over from ``previous`` (the explicit step
        has no state)."""
        if not self.add_pose_offsets:
            return self
        return LaplacianShape(self.op, self.omega + encode_shape(pose, self.op), self.weight, False)

    def prepare(self, V: np.ndarray) -> np.ndarray:
        """The local frames of V: what the energy and the next step need."""
        return local_frames(V, self.op)

    def energy(self, V: np.ndarray, frames: np.ndarray) -> float:
        return self.weight * shape_energy(V, desired_positions(V, self.op, self.omega, frames))

    def step(self, V: np.ndarray, frames: np.ndarray, epsilon: float, volume) -> np.ndarray:
        """One explicit step; ``volume`` is a solver.terms.volume.VolumeGap."""
        desired = desired_positions(V, self.op, self.omega, frames)
        return V + epsilon * (self.weight * (desired - V) + volume.direction(frames[:, 0]))  # f1: the normals


def laplacian_shape(source_rest: np.ndarray, target_rest: np.ndarray, F: np.ndarray, offsets: str,
                    weight: float) -> LaplacianShape:
    """Encode the target (offsets 'target') or the target's rest-shape difference (offsets 'delta')."""
    op = shape_operator(F, source_rest)
    omega = encode_shape(target_rest, op)
    if offsets == "delta":
        omega = omega - encode_shape(source_rest, op)
    return LaplacianShape(op=op, omega=omega, weight=weight, add_pose_offsets=offsets == "delta")
