"""Which vertices lie inside which other part, and how deep.

Two inside tests: fast winding numbers (default) and the paper's ray parity with
bounding-box culling (trimesh's Embree ray queries, AABB or OBB per part,
whichever is tighter). Both cull candidates with the part's bounds first.
Winding numbers and closest points come from each part's own tree
(solver.bvh), refitted where the part is rather than built again.
"""
from dataclasses import dataclass

import numpy as np
import trimesh
from trimesh.ray import ray_pyembree

from solver.bvh import Refit, closest, refit, winding_numbers
from solver.rows import squared_norms
from solver.segmentation import PartGeometry


# Inside a part by less than this fraction of the height (1.75 µm at 1.75 m) is rounding, not penetration:
# a vertex left on a surface (float32 files, a rotation by round-off) tests inside or out by its last bits.
DEPTH_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Penetrations:
    """Vertices inside a part they do not belong to.

    vertex (m,) vertex index; part (m,) the part it is inside; faces (m, 3)
    vertex indices of the closest face of that part; bary (m, 3) barycentric
    coordinates of the closest point on it; depth (m,) distance to that point;
    allowance (m,) the depth it may have (the target's own rest shape has it
    that deep inside: a heavy target's thighs), 0 for most.
    """
    vertex: np.ndarray
    part: np.ndarray
    faces: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    allowance: np.ndarray

    def __len__(self) -> int:
        return len(self.vertex)

    def deeper_than(self, depth: float) -> "Penetrations":
        """The penetrations deeper than ``depth`` beyond their allowance."""
        return self.subset(self.depth > self.allowance + depth)

    def subset(self, keep: np.ndarray) -> "Penetrations":
        """The penetrations where ``keep`` (m,) bool."""
        return Penetrations(self.vertex[keep], self.part[keep], self.faces[keep], self.bary[keep], self.depth[keep],
                            self.allowance[keep])


def empty_penetrations() -> Penetrations:
    return Penetrations(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64),
                        np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def fitted_part(geo: PartGeometry, X: np.ndarray, q: int) -> tuple[np.ndarray, Refit]:
    """Part q's closed-surface points (p, 3) at extended positions X (see PartGeometry.extended), and its
    tree refitted there: what closest_on_part and inside_part query."""
    Xq = X[geo.points(q)]
    return Xq, refit(geo.part_trees[q], Xq)


def closest_on_part(geo: PartGeometry, q: int, part: tuple[np.ndarray, Refit], P: np.ndarray,
                    within: float = np.inf, caps: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point of part q (``part`` = fitted_part(geo, X, q)) to each P (m, 3): on its surface, or on
    its closed surface with ``caps``, among the points within distance ``within``.

    Returns (distance (m,); the closest face's vertex indices (m, 3), into the extended positions;
    barycentric coordinates (m, 3) of the point on it). Where nothing lay within, the distance is inf and
    the face and coordinates mean nothing.
    """
    Xq, fit = part
    near = closest(geo.part_trees[q], fit, Xq, P, within, None if caps else geo.part_caps[q])
    faces = geo.points(q)[geo.local_closed(q)[np.maximum(near.face, 0)]]
    return np.sqrt(near.sq), faces, near.bary


def inside_part(geo: PartGeometry, q: int, part: tuple[np.ndarray, Refit], P: np.ndarray) -> np.ndarray:
    """(m,) bool: each P (m, 3) inside part q's closed surface (``part`` = fitted_part(geo, X, q)), by
    its winding number."""
    Xq, fit = part
    return winding_numbers(geo.part_trees[q], fit, Xq, P) > 0.5


def _in_box(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.all((P >= lo) & (P <= hi), axis=1)


def in_tighter_box(P: np.ndarray, box_points: np.ndarray) -> np.ndarray:
    """(m,) bool: points of P inside the tighter of two boxes of ``box_points``: the axis-aligned one and
    an oriented one along their principal axes (an O(n) fit), whichever has less volume (the paper's
    culling)."""
    lo, hi = box_points.min(0), box_points.max(0)
    centre = box_points.mean(0)
    _, axes = np.linalg.eigh(np.cov((box_points - centre).T))
    local = (box_points - centre) @ axes
    olo, ohi = local.min(0), local.max(0)
    if np.prod(ohi - olo) >= np.prod(hi - lo):
        return _in_box(P, lo, hi)
    return _in_box((P - centre) @ axes, olo, ohi)


def ray_parity_inside(P: np.ndarray, X: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """(m,) bool: points P inside the closed surface (X, closed) by the parity of a ray's crossings."""
    if len(P) == 0:
        return np.zeros(0, bool)
    mesh = trimesh.Trimesh(vertices=X, faces=closed, process=False)
    return ray_pyembree.RayMeshIntersector(mesh).contains_points(P)


def boxed_candidates(V: np.ndarray, X: np.ndarray, geo: PartGeometry, pairs: np.ndarray, pad: float):
    """Yield (part q, vertex indices (c,)): the ``pairs`` (k, n) of q whose vertex lies in q's
    axis-aligned box (at extended positions X) grown by ``pad``, for every q with any."""
    rows = np.flatnonzero(pairs.any(axis=1))
    cols = np.flatnonzero(pairs[rows].any(axis=0))
    lo, hi = (corner[rows] for corner in geo.boxes(X))
    boxed = pairs[np.ix_(rows, cols)]
    for axis in range(3):  # every part at once, an axis at a time: (parts, vertices) masks
        x = V[cols, axis]
        boxed &= (x >= lo[:, axis, None] - pad) & (x <= hi[:, axis, None] + pad)
    for r in np.flatnonzero(boxed.any(axis=1)):
        yield rows[r], cols[np.flatnonzero(boxed[r])]


def _penetrations_of(V: np.ndarray, X: np.ndarray, geo: PartGeometry, found: list[tuple[int, np.ndarray]],
                     allowed: np.ndarray | None, fitted: dict) -> Penetrations:
    """Penetrations of the vertices ``found`` inside each part [(q, vertex indices)], deeper than ``allowed``
    (V (n, 3), X its extended positions); ``fitted``: the parts already refitted at X, {q: fitted_part}."""
    out = []
    for q, inside in found:
        part = fitted[q] if q in fitted else fitted_part(geo, X, q)
        depth, faces, bary = closest_on_part(geo, q, part, V[inside])
        allowance = np.zeros(len(inside)) if allowed is None else allowed[q, inside]
        out.append((inside, np.full(len(inside), q), faces, bary, depth, allowance))
    if not out:
        return empty_penetrations()
    pens = Penetrations(*(np.concatenate(c) for c in zip(*out)))
    return pens if allowed is None else pens.subset(pens.depth > pens.allowance)


def _inside_of(geo: PartGeometry, q: int, part: tuple[np.ndarray, Refit], P: np.ndarray, method: str) -> np.ndarray:
    """(c,) bool: each P (c, 3) inside part q (``part`` = fitted_part(geo, X, q))."""
    if method == "winding":
        return inside_part(geo, q, part, P)
    inside = in_tighter_box(P, part[0])  # the part alone as a compact mesh: Embree's tree spans its points only
    inside[inside] = ray_parity_inside(P[inside], part[0], geo.local_closed(q))
    return inside


@dataclass(frozen=True)
class NearPairs:
    """The (part, vertex) pairs within a margin of the part at positions ``at`` (n, 3), with what they were there.

    part, vertex (p,): the pairs; distance (p,): the vertex's distance to the closed part at ``at``;
    inside (p,) bool: whether it was inside. A pair farther from its part than the vertex has moved since
    plus the most any vertex of the part has moved cannot have crossed the part's surface (exactly: the
    distance cannot have reached zero on the way), so only the others need a new inside test: a vertex of a
    hand on a hip is retested as the hand or the hip moves, not at every step of the whole body.
    """
    at: np.ndarray
    part: np.ndarray
    vertex: np.ndarray
    distance: np.ndarray
    inside: np.ndarray

    def moved(self, V: np.ndarray) -> np.ndarray:
        """(n,) how far every vertex of V (n, 3) moved since ``at``, less a common shift: what counts between a
        vertex and a surface is their motion relative to each other, which a translation of both leaves as
        it is (the pose step moves the whole body by the root's translation)."""
        d = V - self.at
        columns = np.ascontiguousarray(d.T)  # numpy reduces (n, 3) along n 30× slower than (3, n) along its rows
        return np.sqrt(squared_norms(d - 0.5 * (columns.min(1) + columns.max(1))))

    def penetrations(self, V: np.ndarray, geo: PartGeometry, method: str,
                     allowed: np.ndarray | None = None) -> Penetrations:
        """Every near pair with the vertex inside its part at V (n, 3) (see find_penetrations)."""
        moved = self.moved(V)
        parts = np.unique(self.part)
        surface_moved = np.zeros(geo.adjacency.shape[0])
        for q in parts:  # the loop centroids move no more than the part's own vertices
            points = geo.points(q)
            surface_moved[q] = moved[points[points < len(V)]].max()
        inside = self.inside.copy()
        retest = np.flatnonzero(self.distance <= moved[self.vertex] + surface_moved[self.part])
        X = geo.extended(V)
        parts = self.part[retest]
        fitted = {q: fitted_part(geo, X, q) for q in np.unique(parts)}
        for q, part in fitted.items():
            rows = retest[parts == q]
            inside[rows] = _inside_of(geo, q, part, V[self.vertex[rows]], method)
        found = [(q, self.vertex[inside & (self.part == q)]) for q in np.unique(self.part[inside])]
        return _penetrations_of(V, X, geo, found, allowed, fitted)


def near_pairs(V: np.ndarray, geo: PartGeometry, pairs: np.ndarray, margin: float, method: str) -> NearPairs:
    """The (part, vertex) ``pairs`` (k, n) with the vertex within ``margin`` of the closed part, at V (n, 3).

    Between two refreshes of this set, only these pairs need an inside test, as
    long as nothing moves by more than the margin relative to a part.
    """
    X = geo.extended(V)
    found = []
    for q, cand in boxed_candidates(V, X, geo, pairs, margin):
        part = fitted_part(geo, X, q)
        distance, _, _ = closest_on_part(geo, q, part, V[cand], margin, caps=True)
        near = distance <= margin
        vertex = cand[near]
        inside = _inside_of(geo, q, part, V[vertex], method)
        found.append((np.full(len(vertex), q), vertex, distance[near], inside))
    cols = [np.concatenate(c) for c in zip(*found)] if found else \
        [np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)]
    return NearPairs(V, *cols)


def find_penetrations(V: np.ndarray, geo: PartGeometry, testable: np.ndarray, method: str,
                      allowed: np.ndarray | None = None) -> Penetrations:
    """Every (vertex, part) with the vertex inside the part, among ``testable`` (k, n) pairs, deeper than
    its ``allowed`` (k, n) depth (default: none allowed; see rest_overlaps).

    method: 'winding' (axis-aligned culling) or 'ray' (the paper's ray parity
    with the tighter of the axis-aligned and oriented boxes).
    """
    X = geo.extended(V)
    fitted, found = {}, []
    for q, cand in boxed_candidates(V, X, geo, testable, 0.0):
        fitted[q] = fitted_part(geo, X, q)
        found.append((q, cand[_inside_of(geo, q, fitted[q], V[cand], method)]))
    return _penetrations_of(V, X, geo, [(q, inside) for q, inside in found if len(inside)], allowed, fitted)


def rest_overlaps(rest: np.ndarray, geo: PartGeometry, testable: np.ndarray, method: str) -> np.ndarray:
    """(k, n) depth of every testable (part, vertex) pair inside that part in ``rest`` (n, 3), 0 elsewhere:
    what a target's own shape overlaps at rest (a heavy body's thighs), which no pose has to undo."""
    pens = find_penetrations(rest, geo, testable, method)
    allowed = np.zeros(testable.shape)
    allowed[pens.part, pens.vertex] = pens.depth
    return allowed
