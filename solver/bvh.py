"""A bounding volume hierarchy over a triangle mesh whose faces stay and whose vertices move.

Which faces go in which node is decided once, from one set of positions; at any other positions only the
nodes' boxes and moments are recomputed (a refit, O(faces)). A part that moves every iteration of the solver
so never pays a tree build, which is what libigl's trees cost on every call (~1.4 µs a face) and what
dominated the solver's inside tests and near-pair searches. The boxes of a part that bends since the build
loosen, which costs query time, never exactness.

Queries: the closest point of the mesh to each of m points, optionally only within a distance; the
generalised winding number at each point (Barill et al. 2018's fast winding numbers), which tells inside
from outside also where a posed part's surface folds through itself. The sign of the distance from the
closest feature's pseudo-normal would be cheaper, but on such folds it is wrong: 56 of 2,000 points within
a few cm of a bundled pose's upper arm, up to 31 mm away from it.

Compiled with numba; the tests check every query against libigl (point_mesh_squared_distance and the
exact winding_number), the reference.
"""
from dataclasses import dataclass

import numba
import numpy as np
from numba import boolean, float64, int64

# The kernels are compiled for these argument types at import (and cached beside this file): a worker loads
# them once before it forks, not in every job's process.
_POINTS, _INDICES, _FACES = float64[:, ::1], int64[::1], int64[:, ::1]

# Faces per leaf: fewer means deeper trees and more box tests, more means more triangle tests.
LEAF_SIZE = 4
# A node's faces count as one dipole at points farther than this many times its radius from its centroid
# (Barill et al.'s beta; libigl's default is 2). At 1.5 the winding number near the bundled bodies' parts
# was within 0.2 of exact (20,400 points within a few cm of 51 posed parts) and cost 0.63× that of 2;
# a point whose approximation lies within WINDING_EXACT_BAND of 1/2 is summed exactly, so that no
# approximation decides inside or outside.
WINDING_ACCURACY = 1.5
WINDING_EXACT_BAND = 0.35


@dataclass(frozen=True)
class TriangleTree:
    """The hierarchy of a triangle mesh's faces (F, 3), as index arrays (no positions).

    order (F,): faces by leaf; left, right (N,): child nodes, -1 at a leaf, children after their parent;
    start, count (N,): a leaf's slice of ``order``.
    """
    faces: np.ndarray
    order: np.ndarray
    left: np.ndarray
    right: np.ndarray
    start: np.ndarray
    count: np.ndarray


@dataclass(frozen=True)
class Refit:
    """A tree's nodes at one set of positions: lo, hi (N, 3) box corners; moment (N, 3) the sum of the
    faces' area-weighted normals; centre (N, 3) their area-weighted centroid; radius (N,) a bound on the
    distance from it to any of the node's vertices."""
    lo: np.ndarray
    hi: np.ndarray
    moment: np.ndarray
    centre: np.ndarray
    radius: np.ndarray


@dataclass(frozen=True)
class Closest:
    """Closest points of m queries: sq (m,) squared distance, inf where none lay within the bound; face (m,)
    the face, -1 where none; bary (m, 3) barycentric coordinates of the point on it."""
    sq: np.ndarray
    face: np.ndarray
    bary: np.ndarray


def triangle_tree(V: np.ndarray, F: np.ndarray) -> TriangleTree:
    """The tree of faces F (f, 3), split at the median of their centroids at positions V (n, 3)."""
    F = np.ascontiguousarray(F, dtype=np.int64)
    return TriangleTree(F, *_build(V[F].mean(axis=1), LEAF_SIZE))


def refit(tree: TriangleTree, V: np.ndarray) -> Refit:
    """The tree's nodes at positions V (n, 3)."""
    return Refit(*_refit(_floats(V), tree.faces, tree.order, tree.left, tree.right, tree.start, tree.count))


def closest(tree: TriangleTree, fit: Refit, V: np.ndarray, P: np.ndarray, within: float = np.inf,
            skip: np.ndarray | None = None) -> Closest:
    """The closest point of the mesh at V (n, 3), ``fit`` = refit(tree, V), to each of P (m, 3), among the
    points within distance ``within`` (m); ``skip`` (F,) bool: faces not to consider (a closed part's caps)."""
    skip = np.zeros(len(tree.faces), bool) if skip is None else np.ascontiguousarray(skip, dtype=bool)
    return Closest(*_closest(_floats(P), _floats(V), tree.faces, tree.order, tree.left, tree.right, tree.start,
                             tree.count, fit.lo, fit.hi, within * within, skip))


def winding_numbers(tree: TriangleTree, fit: Refit, V: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(m,) generalised winding number of the mesh at V (n, 3), ``fit`` = refit(tree, V), at each of P (m, 3):
    1 inside a closed, outward-oriented surface, 0 outside; exact solid angles of the faces near a point,
    a node's dipole where the point is farther than ``WINDING_ACCURACY`` times the node's radius, and the
    exact sum where that leaves the value within ``WINDING_EXACT_BAND`` of 1/2."""
    P, V = _floats(P), _floats(V)
    args = (tree.faces, tree.order, tree.left, tree.right, tree.start, tree.count, fit.moment, fit.centre, fit.radius)
    w = _winding_numbers(P, V, *args, WINDING_ACCURACY)
    unsure = np.flatnonzero(np.abs(w - 0.5) < WINDING_EXACT_BAND)
    if len(unsure):
        w[unsure] = _winding_numbers(P[unsure], V, *args, np.inf)
    return w


def _floats(A: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(A, dtype=np.float64)


@numba.njit
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit
def _sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


@numba.njit
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@numba.njit
def _distance(a, b):
    d = _sub(a, b)
    return np.sqrt(_dot(d, d))


@numba.njit
def _point(V, v):
    return V[v, 0], V[v, 1], V[v, 2]


@numba.njit
def _box_sq(p, lo, hi, node):
    sq = 0.0
    for d in range(3):
        gap = max(lo[node, d] - p[d], 0.0, p[d] - hi[node, d])
        sq += gap * gap
    return sq


@numba.njit
def _closest_on_triangle(p, a, b, c):
    """Barycentric (u, v, w) of the point of triangle abc closest to p, all 3-tuples (Ericson, Real-Time
    Collision Detection, 5.1.5): by Voronoi region, so a corner or an edge gives exact zeros."""
    ab, ac, ap = _sub(b, a), _sub(c, a), _sub(p, a)
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0
    bp = _sub(p, b)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return 1.0 - v, v, 0.0
    cp = _sub(p, c)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return 1.0 - w, 0.0, w
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - w, w
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return 1.0 - v - w, v, w


@numba.njit
def _on_face(V, faces, f, u, v, w):
    """The point of face f at barycentric (u, v, w), a 3-tuple."""
    a, b, c = _point(V, faces[f, 0]), _point(V, faces[f, 1]), _point(V, faces[f, 2])
    return (u * a[0] + v * b[0] + w * c[0], u * a[1] + v * b[1] + w * c[1], u * a[2] + v * b[2] + w * c[2])


@numba.njit
def _solid_angle(p, a, b, c):
    """Signed solid angle of triangle abc seen from p (Van Oosterom & Strackee 1983), all 3-tuples."""
    x, y, z = _sub(a, p), _sub(b, p), _sub(c, p)
    lx, ly, lz = np.sqrt(_dot(x, x)), np.sqrt(_dot(y, y)), np.sqrt(_dot(z, z))
    det = _dot(x, _cross(y, z))
    den = lx * ly * lz + _dot(x, y) * lz + _dot(y, z) * lx + _dot(z, x) * ly
    return 2.0 * np.arctan2(det, den)


@numba.njit((_POINTS, int64), cache=True)
def _build(centroids, leaf_size):
    n_faces = len(centroids)
    order = np.arange(n_faces)
    size = max(1, 2 * n_faces)
    left, right = np.full(size, -1), np.full(size, -1)
    start, count = np.zeros(size, np.int64), np.zeros(size, np.int64)
    stack = np.zeros(size, np.int64)
    start[0], count[0], n_nodes, top = 0, n_faces, 1, 1
    while top:
        top -= 1
        node = stack[top]
        s, c = start[node], count[node]
        if c <= leaf_size:
            continue
        ids = order[s:s + c]
        extent = np.zeros(3)
        for d in range(3):
            extent[d] = centroids[ids, d].max() - centroids[ids, d].min()
        axis = np.argmax(extent)
        order[s:s + c] = ids[np.argsort(centroids[ids, axis], kind="mergesort")]
        half = c // 2
        left[node], right[node] = n_nodes, n_nodes + 1
        start[n_nodes], count[n_nodes] = s, half
        start[n_nodes + 1], count[n_nodes + 1] = s + half, c - half
        stack[top], stack[top + 1] = n_nodes, n_nodes + 1
        n_nodes += 2
        top += 2
    return order, left[:n_nodes], right[:n_nodes], start[:n_nodes], count[:n_nodes]


@numba.njit((_POINTS, _FACES) + (_INDICES,) * 5, cache=True)
def _refit(V, faces, order, left, right, start, count):
    n = len(left)
    lo, hi = np.empty((n, 3)), np.empty((n, 3))
    moment, centre, radius = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    area = np.zeros(n)
    for node in range(n - 1, -1, -1):  # children come after their parent: every child is done first
        a, b = left[node], right[node]
        if a >= 0:
            area[node] = area[a] + area[b]
            for d in range(3):
                lo[node, d] = min(lo[a, d], lo[b, d])
                hi[node, d] = max(hi[a, d], hi[b, d])
                moment[node, d] = moment[a, d] + moment[b, d]
                centre[node, d] = area[a] * centre[a, d] + area[b] * centre[b, d]
        else:
            lo[node], hi[node] = np.inf, -np.inf
            for k in range(start[node], start[node] + count[node]):
                f = order[k]
                p, q, r = _point(V, faces[f, 0]), _point(V, faces[f, 1]), _point(V, faces[f, 2])
                nx, ny, nz = _cross(_sub(q, p), _sub(r, p))
                twice = np.sqrt(nx * nx + ny * ny + nz * nz)
                moment[node, 0] += 0.5 * nx
                moment[node, 1] += 0.5 * ny
                moment[node, 2] += 0.5 * nz
                area[node] += 0.5 * twice
                for d in range(3):
                    centre[node, d] += 0.5 * twice * (p[d] + q[d] + r[d]) / 3.0
                    lo[node, d] = min(lo[node, d], p[d], q[d], r[d])
                    hi[node, d] = max(hi[node, d], p[d], q[d], r[d])
        for d in range(3):  # a node of zero area (degenerate faces) takes its box's centre
            centre[node, d] = centre[node, d] / area[node] if area[node] > 0.0 else 0.5 * (lo[node, d] + hi[node, d])
        c = _point(centre, node)
        if a >= 0:  # every point of a child lies within its radius of its centre
            radius[node] = max(_distance(c, _point(centre, a)) + radius[a], _distance(c, _point(centre, b)) + radius[b])
        else:
            for k in range(start[node], start[node] + count[node]):
                for corner in range(3):
                    radius[node] = max(radius[node], _distance(c, _point(V, faces[order[k], corner])))
        far = 0.0  # no farther than the box's farthest corner either
        for d in range(3):
            gap = max(centre[node, d] - lo[node, d], hi[node, d] - centre[node, d])
            far += gap * gap
        radius[node] = min(radius[node], np.sqrt(far))
    return lo, hi, moment, centre, radius


@numba.njit((_POINTS, _POINTS, _FACES) + (_INDICES,) * 5 + (_POINTS, _POINTS, float64, boolean[::1]), cache=True)
def _closest(P, V, faces, order, left, right, start, count, lo, hi, bound_sq, skip):
    m = len(P)
    sq, face, bary = np.full(m, np.inf), np.full(m, -1), np.zeros((m, 3))
    stack = np.empty(128, np.int64)
    for j in range(m):
        p, best = _point(P, j), bound_sq
        top = 0
        if _box_sq(p, lo, hi, 0) <= best:
            stack[0], top = 0, 1
        while top:
            top -= 1
            node = stack[top]
            if _box_sq(p, lo, hi, node) > best:  # a nearer face was found since it was pushed
                continue
            if left[node] < 0:
                for k in range(start[node], start[node] + count[node]):
                    f = order[k]
                    if skip[f]:
                        continue
                    u, v, w = _closest_on_triangle(p, _point(V, faces[f, 0]), _point(V, faces[f, 1]),
                                                   _point(V, faces[f, 2]))
                    d = _sub(p, _on_face(V, faces, f, u, v, w))
                    dd = _dot(d, d)
                    if dd <= best:
                        best, face[j] = dd, f
                        bary[j, 0], bary[j, 1], bary[j, 2] = u, v, w
                continue
            near, far = left[node], right[node]
            d_near, d_far = _box_sq(p, lo, hi, near), _box_sq(p, lo, hi, far)
            if d_far < d_near:
                near, far, d_near, d_far = far, near, d_far, d_near
            if d_far <= best:  # the nearer child goes on top: it is searched first and tightens the bound
                stack[top], top = far, top + 1
            if d_near <= best:
                stack[top], top = near, top + 1
        if face[j] >= 0:
            sq[j] = best
    return sq, face, bary


@numba.njit((_POINTS, _POINTS, _FACES) + (_INDICES,) * 5 + (_POINTS, _POINTS, float64[::1], float64), cache=True)
def _winding_numbers(P, V, faces, order, left, right, start, count, moment, centre, radius, accuracy):
    m = len(P)
    out = np.zeros(m)
    stack = np.empty(128, np.int64)
    for j in range(m):
        p = _point(P, j)
        total, stack[0], top = 0.0, 0, 1
        while top:
            top -= 1
            node = stack[top]
            r = _sub(_point(centre, node), p)
            dist = np.sqrt(_dot(r, r))
            if dist > accuracy * radius[node]:  # far: the node's faces as one dipole
                total += _dot(_point(moment, node), r) / (dist * dist * dist)
            elif left[node] >= 0:
                stack[top], stack[top + 1], top = left[node], right[node], top + 2
            else:
                for k in range(start[node], start[node] + count[node]):
                    f = order[k]
                    total += _solid_angle(p, _point(V, faces[f, 0]), _point(V, faces[f, 1]), _point(V, faces[f, 2]))
        out[j] = total / (4.0 * np.pi)
    return out
