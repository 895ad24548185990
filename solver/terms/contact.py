"""The contact term: repulsion (part–part, ground) and attraction (source contacts, ground).

Every contact energy is a sum of squared one-sided residuals
    r = max(0, u · (x_A − x_B) − offset)
between a vertex A and a point B (a barycentric point on a face, a vertex, or
nothing for the ground). The residuals, their directions and endpoints are
what the rigid pose step differentiates.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from solver.units import heights
from solver.terms.inside import Penetrations, boxed_candidates, closest_on_part, find_penetrations, fitted_part
from solver.segmentation import PartGeometry, Segmentation

KEPT_FACTOR = 2.0  # a contact counts as kept while within KEPT_FACTOR × t of what it touched
SUNK_VERTICES = 5  # two parts with this many vertices of one inside the other are on a contact chain


@dataclass(frozen=True)
class SourceContacts:
    """Contacts recorded once on source_pose.

    pairs (c, 2): vertex i close to another part, and its closest vertex j there;
    faces (c, 3), bary (c, 3): the surface point that vertex i touched (the
    attraction holds i to that point, which follows its face).
    ground (g,): vertices within t of the ground.
    pinned (p,), pinned_at (p, 3): ground contacts of an animation that were
    also ground contacts in the previous frame, held at that frame's result
    positions (paper section 6) instead of only at the ground's height, free
    within pin_slack of them.
    """
    pairs: np.ndarray
    faces: np.ndarray
    bary: np.ndarray
    ground: np.ndarray
    pinned: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pinned_at: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pin_slack: float = 0.0

    def pin(self, vertices: np.ndarray, positions: np.ndarray, slack: float) -> "SourceContacts":
        """These contacts with the ground contacts among ``vertices`` pinned at ``positions`` (p, 3),
        free within ``slack`` of them."""
        keep = np.isin(vertices, self.ground)
        return SourceContacts(pairs=self.pairs, faces=self.faces, bary=self.bary,
                              ground=self.ground[~np.isin(self.ground, vertices[keep])],
                              pinned=vertices[keep], pinned_at=positions[keep], pin_slack=slack)


@dataclass(frozen=True)
class Residuals:
    """Stacked residuals of one contact evaluation.

    a (m,) vertex A; b_faces (m, 3), b_bary (m, 3) point B (ignored where
    has_b is false); u (m, 3) direction; offset (m,); weight (m,);
    kind (m,) 0 repulsion, 1 ground repulsion, 2 attraction, 3 ground attraction,
    4 pinned ground contact.
    """
    a: np.ndarray
    b_faces: np.ndarray
    b_bary: np.ndarray
    has_b: np.ndarray
    u: np.ndarray
    offset: np.ndarray
    weight: np.ndarray
    kind: np.ndarray

    def points(self, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of the endpoints A (m, 3) and B (m, 3; zero where there is no B)."""
        B = np.einsum("mk,mkj->mj", self.b_bary, V[self.b_faces]) * self.has_b[:, None]
        return V[self.a], B

    def values(self, V: np.ndarray) -> np.ndarray:
        """(m,) the residuals r at positions V (frozen directions and pairs)."""
        A, B = self.points(V)
        return np.maximum(np.einsum("mj,mj->m", self.u, A - B) - self.offset, 0.0)

    def energies(self, V: np.ndarray) -> tuple[float, float]:
        """(repulsion, attraction) energies Σ w r² at positions V."""
        e = self.weight * self.values(V) ** 2
        return float(e[self.kind <= 1].sum()), float(e[self.kind >= 2].sum())


def seam_neighbourhood(V: np.ndarray, F: np.ndarray, labels: np.ndarray, adjacency: np.ndarray,
                       margin: float) -> np.ndarray:
    """(k, n) bool: [q, i] when vertex i lies within ``margin`` of the seam between its part and adjacent part q."""
    n_parts = adjacency.shape[0]
    near = np.zeros((n_parts, len(V)), dtype=bool)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    a, b = labels[E[:, 0]], labels[E[:, 1]]
    for p, q in zip(*np.nonzero(np.triu(adjacency))):
        cross = ((a == p) & (b == q)) | ((a == q) & (b == p))
        seam = np.unique(E[cross])
        tree = cKDTree(V[seam])
        for own, other in ((p, q), (q, p)):
            idx = np.flatnonzero(labels == own)
            dist, _ = tree.query(V[idx], distance_upper_bound=margin)
            near[other, idx[np.isfinite(dist)]] = True
    return near


def seam_free_pairs(source_rest: np.ndarray, F: np.ndarray, seg: Segmentation, geo: PartGeometry,
                    margin: float) -> np.ndarray:
    """(k, n) bool: the (part, vertex) pairs that may count, whatever the pose: not a vertex against its
    own part, nor against an adjacent part within ``margin`` of their shared seam (on source_rest)."""
    pairs = np.ones((seg.n_parts, len(source_rest)), dtype=bool)
    pairs[seg.labels, np.arange(len(source_rest))] = False
    pairs &= ~seam_neighbourhood(source_rest, F, seg.labels, geo.adjacency, margin)
    return pairs


def checked_pairs(seam_free: np.ndarray, source_pose: np.ndarray, seg: Segmentation, geo: PartGeometry,
                  method: str) -> np.ndarray:
    """(k, n) bool: which (part, vertex) pairs count for penetrations and contacts in this pose.

    The ``seam_free`` pairs (see seam_free_pairs), less those against an adjacent
    part the vertex is already inside in source_pose (the fold of a bent joint
    belongs to the pose, so it is neither pushed out nor kept as a contact).
    """
    testable = seam_free.copy()
    folds = find_penetrations(source_pose, geo, testable, method)
    adjacent = geo.adjacency[seg.labels[folds.vertex], folds.part]
    testable[folds.part[adjacent], folds.vertex[adjacent]] = False
    return testable


def smallest_per_vertex(vertex: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Indices of the entry of least ``cost`` (m,) for every distinct ``vertex`` (m,), sorted by vertex."""
    order = np.lexsort((cost, vertex))
    return order[np.r_[True, vertex[order][1:] != vertex[order][:-1]]] if len(order) else order


def record_contacts(V: np.ndarray, geo: PartGeometry, testable: np.ndarray, t: float, up: np.ndarray,
                    ground: float | None, labels: np.ndarray, adjacent: bool = False) -> SourceContacts:
    """Contacts of the pose V: vertices within t of another (testable) part, and of the ground.

    adjacent: also record contacts with an adjacent part (labels (n,) tell the
    vertex's part). Off by default: beyond the seam margin these are the folds
    of a joint (the armpit, the back of a bent knee), whose extent follows each
    body's shape rather than the pose.
    """
    found = []
    allowed = testable & (adjacent | ~geo.adjacency[:, labels])
    X = geo.extended(V)
    for q, cand in boxed_candidates(V, X, geo, allowed, t):
        dist, faces, bary = closest_on_part(geo, q, fitted_part(geo, X, q), V[cand], t)
        close = dist < t
        found.append((cand[close], faces[close], bary[close], dist[close]))
    vertex, faces, bary, dist = (np.concatenate(c) for c in zip(*found)) if found else (
        np.zeros(0, np.int64), np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros(0))
    # A vertex near two parts keeps its closest contact only: one point to hold it to. Distances equal to
    # 1e-9 t are a tie (a point on the seam of two parts is on both), which the first part takes whatever
    # the units: rounding alone would give some of a hand on the belly-hips seam to either part.
    first = smallest_per_vertex(vertex, np.round(dist / t, 9))
    vertex, faces, bary = vertex[first], faces[first], bary[first]
    j = faces[np.arange(len(faces)), np.argmax(bary, axis=1)] if len(faces) else np.zeros(0, np.int64)
    grounded = np.zeros(0, np.int64) if ground is None else np.flatnonzero(np.abs(heights(V, up) - ground) < t)
    return SourceContacts(pairs=np.column_stack([vertex, j]).astype(np.int64), faces=faces, bary=bary,
                          ground=grounded)


def kept_flags(V: np.ndarray, contacts: SourceContacts, within: float, up: np.ndarray,
               ground: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(c,) bool per contact pair: its vertex within ``within`` of the surface point it touched (followed
    into V), and (g,) per ground contact: within ``within`` of the ground (all False with no ground)."""
    touched = np.einsum("ck,ckj->cj", contacts.bary, V[contacts.faces])
    pairs = np.linalg.norm(V[contacts.pairs[:, 0]] - touched, axis=1) <= within
    near_ground = np.zeros(len(contacts.ground), bool) if ground is None else \
        np.abs(heights(V[contacts.ground], up) - ground) <= within
    return pairs, near_ground


@dataclass(frozen=True)
class ContactWeights:
    repulsion: float
    ground_repulsion: float
    attraction: float
    ground_attraction: float


def contact_residuals(V: np.ndarray, pens: Penetrations, contacts: SourceContacts, t: float,
                      up: np.ndarray, ground: float | None, w: ContactWeights) -> Residuals:
    """All active contact residuals at positions V.

    Repulsion: a vertex inside part P deeper than its allowance, pulled along
    the frozen direction to its closest point on P, up to that allowance. Ground repulsion: a vertex below the ground. Attraction:
    a source contact further than t from the surface point it touched. Ground attraction: a source
    ground contact further than t from the ground. Pinned: a pinned ground
    contact further than its slack from its pin.
    """
    blocks = []

    def add(a, b_faces, b_bary, has_b, u, offset, weight, kind):
        m = len(a)
        blocks.append((a, b_faces, b_bary, np.full(m, has_b), u, offset, np.full(m, weight), np.full(m, kind)))

    if len(pens):
        q = np.einsum("mk,mkj->mj", pens.bary, V[pens.faces])
        to_surface = q - V[pens.vertex]
        u = -to_surface / np.maximum(np.linalg.norm(to_surface, axis=1, keepdims=True), 1e-300)
        add(pens.vertex, pens.faces, pens.bary, True, u, pens.allowance, w.repulsion, 0)
    if ground is not None:
        below = np.flatnonzero(heights(V, up) < ground)
        add(below, np.zeros((len(below), 3), np.int64), np.zeros((len(below), 3)), False,
            np.tile(-up, (len(below), 1)), np.full(len(below), -ground), w.ground_repulsion, 1)
    if len(contacts.pairs):
        i = contacts.pairs[:, 0]
        diff = V[i] - np.einsum("ck,ckj->cj", contacts.bary, V[contacts.faces])
        dist = np.linalg.norm(diff, axis=1)
        far = dist > t
        u = diff[far] / dist[far, None]
        add(i[far], contacts.faces[far], contacts.bary[far], True, u, np.full(far.sum(), t), w.attraction, 2)
    if ground is not None and len(contacts.ground):
        g = contacts.ground
        side = np.sign(heights(V[g], up) - ground)
        far = np.abs(heights(V[g], up) - ground) > t
        g, side = g[far], side[far]
        add(g, np.zeros((len(g), 3), np.int64), np.zeros((len(g), 3)), False,
            side[:, None] * up, side * ground + t, w.ground_attraction, 3)
    if len(contacts.pinned):
        diff = V[contacts.pinned] - contacts.pinned_at
        dist = np.linalg.norm(diff, axis=1)
        far = dist > max(contacts.pin_slack, 1e-300)
        u = diff[far] / dist[far, None]
        add(contacts.pinned[far], np.zeros((far.sum(), 3), np.int64), np.zeros((far.sum(), 3)), False,
            u, np.einsum("mj,mj->m", u, contacts.pinned_at[far]) + contacts.pin_slack, w.ground_attraction, 4)
    if not blocks:
        z = np.zeros(0)
        return Residuals(np.zeros(0, np.int64), np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros(0, bool),
                         np.zeros((0, 3)), z, z, np.zeros(0, np.int64))
    cols = list(zip(*blocks))
    return Residuals(*(np.concatenate(c) for c in cols))
