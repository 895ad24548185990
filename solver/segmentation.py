"""Body-part segmentation: labels, the part tree, seams, joints and part closures.

A segmentation labels every vertex with one part. Faces take the part of the
majority of their vertices (ties: the smallest part index), so each part owns a
set of faces whose boundary loops are its seams with other parts (and any holes
of the template). Those loops are closed by fans from their centroids, making
every part a closed surface for volumes and inside tests.
"""
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import cKDTree

from solver.bvh import TriangleTree, triangle_tree
from solver.errors import InputError
from solver.limits import loads_json
from solver.part_sums import part_moments
from solver.mesh import vertex_adjacency


@dataclass(frozen=True)
class Segmentation:
    """Part labels and hierarchy of one template.

    parts: part names; labels: (n,) part index per vertex; parent: (k,) parent
    index per part, -1 for the root; root: root part index.
    """
    parts: tuple[str, ...]
    labels: np.ndarray
    parent: np.ndarray
    root: int

    @property
    def n_parts(self) -> int:
        return len(self.parts)

    def order(self) -> np.ndarray:
        """Part indices root first, every parent before its children."""
        depth = np.zeros(self.n_parts, dtype=int)
        for p in range(self.n_parts):
            q = p
            while self.parent[q] >= 0:
                depth[p] += 1
                q = self.parent[q]
        return np.argsort(depth, kind="stable")

    def ancestors(self) -> np.ndarray:
        """(k, k) bool: [a, p] is true when a is p or one of p's ancestors."""
        anc = np.eye(self.n_parts, dtype=bool)
        for p in range(self.n_parts):
            q = self.parent[p]
            while q >= 0:
                anc[q, p] = True
                q = self.parent[q]
        return anc

    def chains(self, pairs) -> np.ndarray:
        """(k,) bool: the parts on the tree path between the two parts of any of ``pairs`` (p, 2) part
        indices, both ends and their deepest common ancestor included."""
        anc = self.ancestors()
        depth = anc.sum(axis=0)
        on = np.zeros(self.n_parts, dtype=bool)
        for a, b in np.asarray(pairs, dtype=np.int64).reshape(-1, 2):
            common = np.flatnonzero(anc[:, a] & anc[:, b])
            on |= anc[:, a] ^ anc[:, b]
            on[common[np.argmax(depth[common])]] = True
        return on

    def to_json(self) -> dict:
        return {"parts": list(self.parts), "labels": self.labels.tolist(),
                "parents": {self.parts[p]: self.parts[q] for p, q in enumerate(self.parent) if q >= 0},
                "root": self.parts[self.root]}


def face_labels(F: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(m,) part of each face: the majority label of its three vertices, else the smallest."""
    L = labels[F]
    a, b, c = L[:, 0], L[:, 1], L[:, 2]
    out = np.minimum(np.minimum(a, b), c)
    out = np.where(a == b, a, out)
    out = np.where(b == c, b, out)
    out = np.where(a == c, a, out)
    return out


def part_adjacency(F: np.ndarray, labels: np.ndarray, n_parts: int) -> np.ndarray:
    """(k, k) bool: parts that share an edge of the mesh."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    a, b = labels[E[:, 0]], labels[E[:, 1]]
    cross = a != b
    adj = np.zeros((n_parts, n_parts), dtype=bool)
    adj[a[cross], b[cross]] = True
    return adj | adj.T


def connected_labels(labels: np.ndarray, V: np.ndarray, faces: np.ndarray, max_rounds: int = 10) -> np.ndarray:
    """(n,) int part labels, a copy of ``labels`` (n,) with every part one edge-connected region of the largest
    mesh component of ``faces`` (m, 3): a part's islands other than its largest go to the neighbouring part they
    share most edges with (repeated, at most ``max_rounds`` times, as moved islands can join others); other mesh
    components (eyes, teeth) take the part of the vertex of the largest nearest their centroid, ``V`` (n, 3)."""
    labels, n = labels.copy(), len(labels)
    adj = vertex_adjacency(faces, n)
    _, mesh_comp = connected_components(adj, directed=False)
    body = mesh_comp == np.bincount(mesh_comp).argmax()
    for _ in range(max_rounds):  # islands moved can merge with other islands: repeat
        changed = False
        for p in np.unique(labels[body]):
            idx = np.flatnonzero(body & (labels == p))
            count, comp = connected_components(adj[idx][:, idx], directed=False)
            if count <= 1:
                continue
            keep = np.bincount(comp).argmax()
            for c in range(count):
                if c == keep:
                    continue
                island = idx[comp == c]
                nb = adj[island].indices
                nb_labels = labels[nb][labels[nb] != p]
                if len(nb_labels):
                    labels[island] = np.bincount(nb_labels).argmax()
                    changed = True
        if not changed:
            break
    others = np.flatnonzero(~body)
    if len(others):
        skin = np.flatnonzero(body)
        tree = cKDTree(V[skin])
        for c in np.unique(mesh_comp[others]):
            members = np.flatnonzero(mesh_comp == c)
            labels[members] = labels[skin[tree.query(V[members].mean(0))[1]]]
    return labels


def _parse_labels(raw, parts: list[str], n_vertices: int, source: str) -> np.ndarray:
    if not isinstance(raw, list):
        raise InputError(source, "'labels' must be a list with one part per vertex")
    if len(raw) != n_vertices:
        raise InputError(source, f"'labels' has {len(raw)} entries but the meshes have {n_vertices} vertices")
    index = {name: i for i, name in enumerate(parts)}
    if all(isinstance(x, str) for x in raw):
        try:
            return np.array([index[x] for x in raw], dtype=np.int64)
        except KeyError as exc:
            raise InputError(source, f"'labels' names an unknown part {str(exc)[:100]}") from None
    # part indices: Python integers (not bools, floats or anything else), checked in range before numpy
    # sees them (10**30 would overflow int64, 1e400 is infinite)
    for i, x in enumerate(raw):
        if type(x) is not int:
            raise InputError(source, f"'labels' entry {i} is {str(x)[:40]!s}: labels must all be part indices "
                                     "(integers) or all part names")
        if not 0 <= x < len(parts):
            shown = str(x) if abs(x) < 10 ** 30 else f"{str(x)[:12]}... ({len(str(abs(x)))} digits)"
            raise InputError(source, f"'labels' entry {i} is {shown}, not a part index in 0..{len(parts) - 1}")
    return np.array(raw, dtype=np.int64)


def _infer_parents(adj: np.ndarray, root: int) -> np.ndarray:
    """Breadth-first tree of the part adjacency graph rooted at ``root``."""
    order, pred = breadth_first_order(sp.csr_matrix(adj.astype(np.int8)), root, directed=False)
    parent = np.where(pred < 0, -1, pred).astype(np.int64)
    parent[root] = -1
    reached = np.zeros(len(adj), dtype=bool)
    reached[order] = True
    parent[~reached] = -2  # marks parts not connected to the tree
    return parent


def load_segmentation(data, n_vertices: int, F: np.ndarray, source: str = "segmentation.json") -> Segmentation:
    """Parse and check a segmentation (a dict, JSON text/bytes or a path) for a template with faces F."""
    if isinstance(data, (str, Path)) and Path(str(data)).suffix == ".json" and Path(str(data)).exists():
        source = Path(str(data)).name
        data = Path(str(data)).read_text()
    if isinstance(data, (bytes, str)):
        data = loads_json(data, source)
    if not isinstance(data, dict):
        raise InputError(source, "must be a JSON object with 'parts' and 'labels'")
    parts = data.get("parts")
    if not isinstance(parts, list) or not parts or not all(isinstance(p, str) for p in parts):
        raise InputError(source, "'parts' must be a non-empty list of part names")
    if len(set(parts)) != len(parts):
        raise InputError(source, "'parts' has duplicate names")
    labels = _parse_labels(data.get("labels"), parts, n_vertices, source)
    counts = np.bincount(labels, minlength=len(parts))
    if (counts == 0).any():
        raise InputError(source, f"part '{parts[int(np.argmin(counts))]}' has no vertices")
    index = {name: i for i, name in enumerate(parts)}
    adj = part_adjacency(F, labels, len(parts))
    root_name = data.get("root")
    if root_name is not None and not isinstance(root_name, str):
        raise InputError(source, "'root' must be a part name")
    if root_name is not None and root_name not in index:
        raise InputError(source, f"'root' names an unknown part '{root_name}'")
    parents = data.get("parents")
    if parents is None:
        root = index[root_name] if root_name is not None else int(np.argmax(adj.sum(1)))
        parent = _infer_parents(adj, root)
    else:
        if not isinstance(parents, dict):
            raise InputError(source, "'parents' must map part names to parent part names")
        parent = np.full(len(parts), -1, dtype=np.int64)
        for child, par in parents.items():
            if not isinstance(par, str) or child not in index or par not in index:
                raise InputError(source, f"'parents' names an unknown part ('{child[:80]}': '{str(par)[:80]}')")
            parent[index[child]] = index[par]
        roots = [p for p in range(len(parts)) if parent[p] < 0]
        if root_name is not None and index[root_name] not in roots:
            raise InputError(source, f"'root' part '{root_name}' has a parent")
        if len(roots) != 1:
            raise InputError(source, f"'parents' must leave exactly one root, found {[parts[r] for r in roots]}")
        root = roots[0]
        for p in range(len(parts)):
            seen, q = set(), p
            while q >= 0:
                if q in seen:
                    raise InputError(source, f"'parents' has a cycle through '{parts[p]}'")
                seen.add(q)
                q = parent[q]
        for p in range(len(parts)):  # a part that touches no other is separate pieces (shells), joined where nearest
            if parent[p] >= 0 and not adj[p, parent[p]] and adj[p].any():
                raise InputError(source, f"part '{parts[p]}' does not touch its parent '{parts[parent[p]]}'")
    if (parent == -2).any():
        raise InputError(source, f"part '{parts[int(np.argmax(parent == -2))]}' is not connected to the "
                                 f"part tree rooted at '{parts[root]}'")
    return Segmentation(parts=tuple(parts), labels=labels, parent=parent, root=root)


@dataclass(frozen=True)
class PartGeometry:
    """Closed surfaces of all parts, as index arrays.

    face_part: (m,) part of each mesh face. loop_average: (l, n) sparse matrix
    whose row j averages the vertices of boundary loop j (its centroid).
    closed_faces: (T, 3) int64 triangles of every closed part, indexing the extended
    vertex array [V; loop centroids]; closed_part: (T,) int64 part of each;
    closed_is_cap: (T,) true for the fan triangles. seam_vertices[p]: vertices
    on the seam between p and its parent. adjacency: (k, k) parts sharing an edge.
    """
    face_part: np.ndarray
    loop_average: sp.csr_matrix
    closed_faces: np.ndarray
    closed_part: np.ndarray
    closed_is_cap: np.ndarray
    seam_vertices: tuple[np.ndarray, ...]
    adjacency: np.ndarray
    part_closed: tuple[np.ndarray, ...] = ()
    part_surface: tuple[np.ndarray, ...] = ()
    part_points: tuple[np.ndarray, ...] = ()
    part_local_closed: tuple[np.ndarray, ...] = ()
    part_trees: tuple[TriangleTree, ...] = ()
    part_caps: tuple[np.ndarray, ...] = ()

    def extended(self, V: np.ndarray) -> np.ndarray:
        """(n + l, 3): V followed by the loop centroids at positions V."""
        return np.vstack([V, self.loop_average @ V])

    def surface(self, p: int) -> np.ndarray:
        """(m_p, 3) the mesh faces of part p (no caps)."""
        return self.part_surface[p]

    def closed(self, p: int) -> np.ndarray:
        """(m_p + f_p, 3) faces of part p closed by its caps, indexing ``extended(V)``."""
        return self.part_closed[p]

    def points(self, p: int) -> np.ndarray:
        """Indices into ``extended(V)`` of the points of part p's closed surface."""
        return self.part_points[p]

    def local_closed(self, p: int) -> np.ndarray:
        """Part p's closed faces indexing ``extended(V)[points(p)]``: a compact mesh of the part alone."""
        return self.part_local_closed[p]

    def boxes(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, 3) lower and (k, 3) upper corners of every part's axis-aligned box at extended positions X."""
        points = X[np.concatenate(self.part_points)]
        starts = np.cumsum([0] + [len(p) for p in self.part_points[:-1]])
        return np.minimum.reduceat(points, starts), np.maximum.reduceat(points, starts)


def _boundary_loops(Fp: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Boundary of a face set, grouped into loops (connected components of boundary edges).

    Returns (loop vertex arrays, boundary edges (b, 2), loop index of each edge).
    """
    E = np.concatenate([Fp[:, [0, 1]], Fp[:, [1, 2]], Fp[:, [2, 0]]])
    key = np.sort(E[:, 0] * (1 << 32) + E[:, 1])
    rkey = E[:, 1] * (1 << 32) + E[:, 0]
    # a directed edge is on the boundary when no face has its reverse (np.isin's answer, in 0.4× its time)
    boundary = E[key[np.minimum(np.searchsorted(key, rkey), len(key) - 1)] != rkey]
    if len(boundary) == 0:
        return [], boundary, np.zeros(0, dtype=np.int64)
    verts, inv = np.unique(boundary, return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(verts),) * 2)
    n_loops, comp = connected_components(g, directed=False)
    return [verts[comp == j] for j in range(n_loops)], boundary, comp[inv[:, 0]]


# a separate piece's seam with its parent: its vertices within twice the gap between the two, plus this share of
# the piece's size (the gap at a joint of shells is uneven: a cut's rim stands closer than its centre)
SEAM_BAND = 0.02


def facing_vertices(V: np.ndarray, mine: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """The vertices of ``mine`` (indices into V (n, 3)) that face ``theirs`` across the gap between them: the seam
    of a part of separate pieces (a robot's shell) with its parent, which shares no edge with it."""
    d = cKDTree(V[theirs]).query(V[mine])[0]
    size = float(np.linalg.norm(np.ptp(V[mine], axis=0)))
    return mine[d <= 2 * d.min() + SEAM_BAND * size]


def part_geometry(F: np.ndarray, seg: Segmentation, V: np.ndarray) -> PartGeometry:
    """Faces, boundary loops, closing fans, parent seams and face trees of every part of the mesh (V, F).

    V (n, 3) is where the trees split the faces (any pose of the mesh: the split decides how fast the
    queries are, not what they answer).
    """
    n_vertices = len(V)
    fp = face_labels(F, seg.labels)
    loops, closed, closed_part, is_cap, part_vertices = [], [], [], [], []
    for p in range(seg.n_parts):
        Fp = F[fp == p]
        if len(Fp) == 0:
            raise InputError("segmentation", f"part '{seg.parts[p]}' owns no face (too few vertices)")
        part_loops, boundary, loop_of_edge = _boundary_loops(Fp)
        # The fan reverses each boundary edge so the closed part stays consistently oriented.
        centre = n_vertices + len(loops) + loop_of_edge
        fan = np.column_stack([boundary[:, 1], boundary[:, 0], centre])
        loops.extend(part_loops)
        closed += [Fp, fan]
        closed_part += [np.full(len(Fp) + len(fan), p)]
        is_cap += [np.zeros(len(Fp), bool), np.ones(len(fan), bool)]
        part_vertices.append(np.unique(Fp))
    rows = np.concatenate([np.full(len(l), j) for j, l in enumerate(loops)]) if loops else np.zeros(0, int)
    cols = np.concatenate(loops) if loops else np.zeros(0, int)
    weights = np.concatenate([np.full(len(l), 1.0 / len(l)) for l in loops]) if loops else np.zeros(0)
    loop_average = sp.csr_matrix((weights, (rows, cols)), shape=(len(loops), n_vertices))
    seams = []
    adjacency = part_adjacency(F, seg.labels, seg.n_parts)
    for p in range(seg.n_parts):
        q = seg.parent[p]
        s = np.zeros(0, np.int64) if q < 0 else np.intersect1d(part_vertices[p], part_vertices[q])
        if q >= 0 and len(s) == 0 and not adjacency[p].any():
            s = facing_vertices(V, part_vertices[p], part_vertices[q])
        if q >= 0 and len(s) == 0:
            raise InputError("segmentation",
                             f"part '{seg.parts[p]}' shares no seam with its parent '{seg.parts[q]}'")
        seams.append(s)
    closed_faces, closed_part, is_cap = np.vstack(closed), np.concatenate(closed_part), np.concatenate(is_cap)
    closed_faces, closed_part = closed_faces.astype(np.int64, order="C"), closed_part.astype(np.int64)  # the kernels' types
    # The per-part arrays are sliced once here: the inside tests ask for them every iteration.
    part_closed = tuple(closed_faces[closed_part == p] for p in range(seg.n_parts))
    part_surface = tuple(closed_faces[(closed_part == p) & ~is_cap] for p in range(seg.n_parts))
    points = [np.unique(c) for c in part_closed]
    local_closed = tuple(np.searchsorted(p, c) for p, c in zip(points, part_closed))
    geo = PartGeometry(face_part=fp, loop_average=loop_average, closed_faces=closed_faces,
                       closed_part=closed_part, closed_is_cap=is_cap, seam_vertices=tuple(seams),
                       adjacency=adjacency, part_closed=part_closed,
                       part_surface=part_surface, part_points=tuple(points), part_local_closed=local_closed,
                       part_caps=tuple(is_cap[closed_part == p] for p in range(seg.n_parts)))
    X = geo.extended(V)
    return replace(geo, part_trees=tuple(triangle_tree(X[p], c) for p, c in zip(points, local_closed)))


def joints(V: np.ndarray, seg: Segmentation, geo: PartGeometry) -> np.ndarray:
    """(k, 3) rotation centre per part: its parent seam's centroid; the root's own centroid."""
    out = np.empty((seg.n_parts, 3))
    for p in range(seg.n_parts):
        idx = geo.seam_vertices[p] if seg.parent[p] >= 0 else np.flatnonzero(seg.labels == p)
        out[p] = V[idx].mean(0)
    return out


def part_motions(a: np.ndarray, b: np.ndarray, labels: np.ndarray, n_parts: int) -> tuple[np.ndarray, np.ndarray]:
    """Best rigid motion of every part from a to b (both (n, 3)), Kabsch: R (k, 3, 3), t (k, 3), b ≈ R a + t.

    All parts at once: the cross-covariances from per-part sums (Σ a bᵀ − N c_a c_bᵀ, about each part's
    first vertex so that nothing cancels far from the origin) and one batched SVD.
    """
    origin = np.zeros((n_parts, 3))
    first = np.full(n_parts, len(labels))
    np.minimum.at(first, labels, np.arange(len(labels)))
    present = first < len(labels)
    origin[present] = a[first[present]]
    a0 = a - origin[labels]
    b0 = b - origin[labels]
    count, sa, sb, sab = part_moments(a0, b0, labels, n_parts)
    N = np.maximum(count, 1)[:, None]
    ca, cb = sa / N, sb / N
    H = sab - count[:, None, None] * ca[:, :, None] * cb[:, None, :]
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)))
    Vt[:, 2] *= d[:, None]
    R = np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)
    R[count < 3] = np.eye(3)
    t = (cb + origin) - np.einsum("kij,kj->ki", R, ca + origin)
    t[count == 0] = 0.0
    return R, t
