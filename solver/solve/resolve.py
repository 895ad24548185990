"""The last step of a transfer: push the few vertices still inside another part (or below the
ground) out to its surface, the surface around them following smoothly.

The iteration leaves shallow penetrations where a contact is pressed (a hand on a belly, a foot
against a shin): the pose step moves rigid parts, so a part's surface cannot conform to the one
it touches. Here each penetrating vertex gets the displacement that takes it just outside, and
the vertices of its neighbourhood (connected to it on the mesh, within a radius) take the
harmonic interpolation of those displacements, zero on the neighbourhood's border: a local dent
where the two surfaces meet, like soft tissue pressed together. The contact is kept (the vertex
ends on the surface it touched) and nothing else moves.

Every surface a vertex has been found inside during the rounds is kept as a plane (OutsidePlanes): the
vertex is moved outside all of its planes at once, and a vertex already pushed out stays a seed with
no move, so that its neighbours' dents do not drag it back in. Pushed out of one surface at a time, a
hand in the fold of a big belly over the hip went from one into the other, round after round.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from solver.units import heights
from solver.terms.inside import Penetrations, find_penetrations
from solver.segmentation import PartGeometry
from solver.mesh import vertex_adjacency

ROUNDS = 8  # displacement rounds; each re-tests, since a dent can leave a neighbour just inside (a hand the
# filter sank 15-20 mm into a belly and its belt came out within 1 mm in 5-8 rounds)


GROUND = -1  # the surface key of the ground among OutsidePlanes' parts
DYKSTRA_SWEEPS = 32  # sweeps of the projection onto a vertex's planes: 2-3 planes meet to 1e-6 of a depth


@dataclass(frozen=True)
class OutsidePlanes:
    """The outside of every surface a vertex was found inside, as a plane: vertex (m,); part (m,) the surface's
    part (GROUND for the ground); normal (m, 3) unit, pointing out of it; level (m,): the vertex is outside where
    normal · x >= level. At most one plane per (vertex, part), sorted by vertex."""
    vertex: np.ndarray
    part: np.ndarray
    normal: np.ndarray
    level: np.ndarray

    @staticmethod
    def empty() -> "OutsidePlanes":
        return OutsidePlanes(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))

    def updated(self, found: "OutsidePlanes") -> "OutsidePlanes":
        """These planes with ``found``'s added, a (vertex, part) found again taking its new plane."""
        vertex, part = np.concatenate([found.vertex, self.vertex]), np.concatenate([found.part, self.part])
        _, first = np.unique(np.column_stack([vertex, part]), axis=0, return_index=True)  # found's come first
        return OutsidePlanes(vertex[first], part[first], np.concatenate([found.normal, self.normal])[first],
                             np.concatenate([found.level, self.level])[first])


def surface_planes(V: np.ndarray, pens: Penetrations, up: np.ndarray, ground: float | None,
                   tolerance: float) -> OutsidePlanes:
    """The planes (see OutsidePlanes) of the vertices of ``pens`` and of those more than ``tolerance`` below the
    ground: through the closest point of the surface a vertex is inside, normal to the way out (from the vertex
    to that point), and the ground's own plane."""
    q = np.einsum("mk,mkj->mj", pens.bary, V[pens.faces])
    out = q - V[pens.vertex]
    normal = out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)
    vertex, part, normals, level = [pens.vertex], [pens.part], [normal], [np.einsum("mj,mj->m", normal, q)]
    if ground is not None:
        below = np.flatnonzero(heights(V, up) < ground - tolerance)
        vertex.append(below)
        part.append(np.full(len(below), GROUND))
        normals.append(np.tile(up, (len(below), 1)))
        level.append(np.full(len(below), float(ground)))
    return OutsidePlanes(np.concatenate(vertex), np.concatenate(part), np.concatenate(normals),
                         np.concatenate(level)).updated(OutsidePlanes.empty())


def outward_displacements(V: np.ndarray, planes: OutsidePlanes, seeds: np.ndarray, clearance: float) -> np.ndarray:
    """(p, 3) for each of ``seeds`` (p,) sorted, vertices with a plane: the shortest displacement that takes the
    vertex ``clearance`` outside every one of its planes at once (Dykstra's projection onto their intersection).

    One plane at a time (the longest way out), a vertex in the corner of two surfaces (a hand laid in the fold
    of a big belly over the hip) is pushed out of one into the other and back, round after round; together,
    it leaves the corner. Where the planes leave no way out (a vertex squeezed between opposite surfaces) the
    sweeps end at a compromise between them, which the next round tests again."""
    rows = np.flatnonzero(np.isin(planes.vertex, seeds))
    vertex, normal = planes.vertex[rows], planes.normal[rows]
    need = planes.level[rows] + clearance - np.einsum("mj,mj->m", normal, V[vertex])  # normal · d >= need
    at = np.searchsorted(seeds, vertex)
    # each plane's rank among its vertex's: the planes of one rank are projected onto together
    rank = np.arange(len(rows)) - np.searchsorted(vertex, vertex)
    d = np.zeros((len(seeds), 3))
    increments = np.zeros((len(rows), 3))
    for _ in range(DYKSTRA_SWEEPS):
        for r in range(int(rank.max(initial=-1)) + 1):
            i = np.flatnonzero(rank == r)
            y = d[at[i]] + increments[i]
            short = np.maximum(need[i] - np.einsum("mj,mj->m", normal[i], y), 0.0)
            d[at[i]] = y + short[:, None] * normal[i]
            increments[i] = y - d[at[i]]
    return d


def yielding_planes(V: np.ndarray, pens: Penetrations, fixed: np.ndarray) -> OutsidePlanes:
    """For the vertices of ``pens`` that are ``fixed`` (a rigid piece's, which cannot move), a plane (see
    OutsidePlanes) for each free corner of the face each is inside of, through that vertex, normal to the way
    from the face's closest point to it: the surface pressed by a piece yields instead of the piece. Its part
    key is below GROUND, one per piece vertex, so that a corner keeps one plane for each vertex pressing it."""
    stuck = np.flatnonzero(fixed[pens.vertex])
    q = np.einsum("mk,mkj->mj", pens.bary[stuck], V[pens.faces[stuck]])
    piece_vertex = pens.vertex[stuck]
    back = V[piece_vertex] - q
    normal = back / np.maximum(np.linalg.norm(back, axis=1, keepdims=True), 1e-300)
    corners = pens.faces[stuck].ravel()
    free = ~fixed[corners]
    rows = np.repeat(np.arange(len(stuck)), 3)[free]
    return OutsidePlanes(corners[free], GROUND - 1 - piece_vertex[rows], normal[rows],
                         np.einsum("mj,mj->m", normal, V[piece_vertex])[rows]).updated(OutsidePlanes.empty())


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
    surface one is inside of moves back past it (yielding_planes).
    """
    adjacency = vertex_adjacency(F, len(V))
    planes = OutsidePlanes.empty()  # every surface a vertex has been inside in these rounds
    for round_ in range(ROUNDS + 1):
        pens = find_penetrations(V, geo, testable, settings.method, allowed).deeper_than(settings.tolerance)
        found = surface_planes(V, pens, settings.up, settings.ground, settings.tolerance)
        if len(found.vertex) == 0 or round_ == ROUNDS:
            return V, pens
        planes = planes.updated(found)
        if fixed is not None:
            planes = planes.updated(yielding_planes(V, pens, fixed))
        # Every vertex found inside in these rounds is a seed, those now outside with no move: a dent spread
        # from its neighbours would otherwise drag it back in (a palm pushed out of the belly, round after round
        # back into the hip it had left).
        seeds = np.unique(planes.vertex)
        if fixed is not None:
            seeds = seeds[~fixed[seeds]]
        moves = outward_displacements(V, planes, seeds, settings.clearance)
        length = np.linalg.norm(moves, axis=1)
        region = neighbourhood(adjacency, V, seeds[length > 0], settings.radius + 2 * float(length.max(initial=0)))
        V = V + harmonic_spread(adjacency, region, seeds, moves)
