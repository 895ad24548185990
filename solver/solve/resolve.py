"""The last step of a transfer: push the few vertices still inside another part (or below the
ground) out to its surface, the surface around them following smoothly.

The iteration leaves shallow penetrations where a contact is pressed (a hand on a belly, a foot
against a shin): the pose step moves rigid parts, so a part's surface cannot conform to the one
it touches. Here each penetrating vertex gets the displacement that takes it just outside, and
the vertices of its neighbourhood (connected to it on the mesh, within a radius) take the
harmonic interpolation of those displacements, zero on the neighbourhood's border: a local dent
where the two surfaces meet, like soft tissue pressed together. The contact is kept (the vertex
ends on the surface it touched) and nothing else moves.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from solver.units import heights
from solver.terms.contact import smallest_per_vertex
from solver.terms.inside import Penetrations, find_penetrations
from solver.segmentation import PartGeometry
from solver.mesh import vertex_adjacency

ROUNDS = 4  # displacement rounds; each re-tests, since a dent can leave a neighbour just inside


def outward_displacements(V: np.ndarray, pens: Penetrations, clearance: float, up: np.ndarray,
                          ground: float | None, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of ``pens`` or more than ``tolerance`` below the ground (p,), and the displacement (p, 3)
    that takes each ``clearance`` beyond the closest point of that surface (the longest one, if several)."""
    q = np.einsum("mk,mkj->mj", pens.bary, V[pens.faces])
    out = q - V[pens.vertex]
    out += clearance * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)
    vertex, move = [pens.vertex], [out]
    if ground is not None:
        below = np.flatnonzero(heights(V, up) < ground - tolerance)
        vertex.append(below)
        move.append((ground + clearance - heights(V[below], up))[:, None] * up)
    vertex, move = np.concatenate(vertex), np.concatenate(move)
    # A vertex inside two surfaces takes the longest of its displacements.
    first = smallest_per_vertex(vertex, -np.linalg.norm(move, axis=1))
    return vertex[first], move[first]


def yielding_surfaces(V: np.ndarray, pens: Penetrations, fixed: np.ndarray, clearance: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """For the vertices of ``pens`` that are ``fixed`` (a rigid piece's, which cannot move), the corners of the
    face each is inside of and the displacement (p, 3) that takes that face ``clearance`` past the vertex:
    the surface pressed by a piece yields instead of the piece. Corners that are fixed themselves stay."""
    stuck = np.flatnonzero(fixed[pens.vertex])
    q = np.einsum("mk,mkj->mj", pens.bary[stuck], V[pens.faces[stuck]])
    back = V[pens.vertex[stuck]] - q
    back += clearance * back / np.maximum(np.linalg.norm(back, axis=1, keepdims=True), 1e-300)
    corners, moves = pens.faces[stuck].ravel(), np.repeat(back, 3, axis=0)
    free = ~fixed[corners]
    return corners[free], moves[free]


def neighbourhood(adjacency: sp.csr_matrix, V: np.ndarray, seeds: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: the vertices connected to ``seeds`` through mesh edges without leaving ``radius``
    of the nearest seed."""
    dist, _ = cKDTree(V[seeds]).query(V, distance_upper_bound=radius)
    allowed = np.isfinite(dist)
    region = np.zeros(len(V), bool)
    region[seeds] = True
    while True:
        grown = region | ((adjacency @ region.astype(float)) > 0) & allowed
        if grown.sum() == region.sum():
            return region
        region = grown


def harmonic_spread(adjacency: sp.csr_matrix, region: np.ndarray, seeds: np.ndarray,
                    seed_moves: np.ndarray) -> np.ndarray:
    """(n, 3) displacements: ``seed_moves`` (p, 3) at ``seeds``, harmonic (uniform weights) over the
    rest of ``region`` (n,) bool, zero outside it."""
    n = len(region)
    D = np.zeros((n, 3))
    D[seeds] = seed_moves
    free = region.copy()
    free[seeds] = False
    free_idx = np.flatnonzero(free)
    if len(free_idx):
        degree = np.asarray(adjacency.sum(axis=1)).ravel()
        L = sp.diags(degree) - adjacency
        L_ff = L[free_idx][:, free_idx].tocsc()
        rhs = -(L[free_idx] @ D)
        D[free_idx] = spsolve(L_ff, rhs).reshape(len(free_idx), 3)
    return D


@dataclass(frozen=True)
class ResolveOptions:
    """How the last step pushes vertices out, lengths in the vertices' units: method: the inside test
    ('winding' or 'ray'); clearance: how far beyond the surface (or above the ground) a vertex ends; radius: how
    far from it its neighbours follow; up (3,) and ground (its height, or None): the ground; tolerance: the depth
    (inside a part or below the ground) that counts as touching, not inside."""
    method: str
    clearance: float
    radius: float
    up: np.ndarray
    ground: float | None
    tolerance: float = 0.0


def resolve_penetrations(V: np.ndarray, F: np.ndarray, geo: PartGeometry, testable: np.ndarray,
                         settings: ResolveOptions, allowed: np.ndarray | None = None,
                         fixed: np.ndarray | None = None) -> tuple[np.ndarray, Penetrations]:
    """(n, 3) V with every vertex inside a testable (part, vertex) pair of ``testable`` (k, n), or below the
    ground, moved settings.clearance outside, its neighbours within settings.radius following; and the
    penetrations left at it (none unless ROUNDS did not suffice).

    allowed (k, n): depths the pairs may have (solver.terms.inside.rest_overlaps); fixed (n,) bool: vertices
    that keep their place (rigid pieces, solver.terms.pieces): what is inside one moves out of it, and the
    surface one is inside of moves back past it (yielding_surfaces).
    """
    adjacency = vertex_adjacency(F, len(V))
    for round_ in range(ROUNDS + 1):
        pens = find_penetrations(V, geo, testable, settings.method, allowed).deeper_than(settings.tolerance)
        seeds, moves = outward_displacements(V, pens, settings.clearance, settings.up, settings.ground,
                                             settings.tolerance)
        if fixed is not None and fixed[seeds].any():
            corners, backs = yielding_surfaces(V, pens, fixed, settings.clearance)
            keep = ~fixed[seeds]
            seeds, moves = np.concatenate([seeds[keep], corners]), np.concatenate([moves[keep], backs])
            first = smallest_per_vertex(seeds, -np.linalg.norm(moves, axis=1))
            seeds, moves = seeds[first], moves[first]
        if len(seeds) == 0 or round_ == ROUNDS:
            return V, pens
        deepest = float(np.linalg.norm(moves, axis=1).max())
        region = neighbourhood(adjacency, V, seeds, settings.radius + 2 * deepest)
        V = V + harmonic_spread(adjacency, region, seeds, moves)
