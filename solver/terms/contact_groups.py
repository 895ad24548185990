"""Contact groups: the source pose's contacts by part pair, kind and connected patch, and which are held.

A contact of source_pose is one of three kinds:

- ``morphology``: the body's own shape makes it (a heavy body's inner
  thighs), not the pose, so by default it is not held: a thin target would
  otherwise have its legs pulled together until they cross (paper section 7).
  Either its vertex is already within t of (or inside) the same part in
  source_rest, or (a girth contact, see girth_groups) the pose closed a rest
  gap that the target's thinner surfaces there open again by half or more: the
  thighs of a heavy body standing, apart in its A-pose rest, touch because of
  their girth, which the thin target does not have.
- ``pose``: every other contact between two parts (a hand on a hip).
- ``ground``: a vertex within t of the ground.

Contacts are grouped by part pair (or part and ground), kind and connected
patch: the contact vertices of a pair joined by mesh edges, and each vertex to
the vertex it touches. A group's id is ``"<part>~<part>:<k>"`` (part names
sorted, ``ground`` last for a ground group; k counts that pair's groups, the
largest first), so an animator can drop or keep one group by id, or every
group of a pair by ``"<part>~<part>"``.
"""
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solver.terms.contact import SourceContacts
from solver.errors import InputError
from solver.segmentation import PartGeometry, Segmentation, part_motions
from solver.terms.inside import closest_on_part, fitted_part, inside_part
from solver.options import ContactKind, TransferOptions
from solver.rows import squared_norms
from solver.mesh import vertex_adjacency, vertex_normals

GROUND = "ground"


@dataclass(frozen=True)
class ContactGroup:
    """One connected patch of one kind of contact between two parts (or a part and the ground).

    id: ``"<part>~<part>:<k>"``; parts: the two part names (the second is
    ``ground`` for a ground group); kind: a ContactKind; pairs: indices into the
    SourceContacts' pairs; ground: indices into its ground contacts; held:
    whether the solver holds them.
    """
    id: str
    parts: tuple[str, str]
    kind: ContactKind
    pairs: np.ndarray
    ground: np.ndarray
    held: bool

    @property
    def pair_name(self) -> str:
        return "~".join(self.parts)


def morphology_pairs(contacts: SourceContacts, source_rest: np.ndarray, geo: PartGeometry, labels: np.ndarray,
                     t: float) -> np.ndarray:
    """(c,) bool: the contact pairs whose vertex is within ``t`` of, or inside, the part it touches
    (the part of its touched face) already in source_rest (n, 3)."""
    vertex = contacts.pairs[:, 0]
    touched = labels[contacts.faces[:, 0]] if len(vertex) else np.zeros(0, np.int64)
    morph = np.zeros(len(vertex), bool)
    X = geo.extended(source_rest)
    for q in np.unique(touched):
        rows = np.flatnonzero(touched == q)
        P, part = source_rest[vertex[rows]], fitted_part(geo, X, q)
        dist, _, _ = closest_on_part(geo, q, part, P, t)
        morph[rows] = (dist < t) | inside_part(geo, q, part, P)
    return morph


# A pose group is a girth contact when the target's surfaces at its pairs lie, in the median, at least this
# fraction of the pairs' rest gap further in than the source's (surface_retreat). On the bundled and held-out
# cases: a heavy source's standing thighs 1.27 (its pairs 0.49 to 2.6); every reach of a hand, forearm or
# foot 0.21 or less (a forearm on a belly, heavy onto thin), most within ±0.1.
GIRTH_RATIO = 0.5


def surface_retreat(source_rest: np.ndarray, target_rest: np.ndarray, faces: np.ndarray, labels: np.ndarray,
                    n_parts: int, up: np.ndarray) -> np.ndarray:
    """(n,) how far each vertex of target_rest lies inside source_rest's surface there, along its normal (> 0:
    the target is thinner there), with the target scaled to the source's height along ``up`` (3,) and each part
    placed on the source's part by its best rigid motion: what is left is girth, not size or proportions.
    Both (n, 3), one unit; the result in it."""
    T = target_rest * (np.ptp(source_rest @ up) / max(np.ptp(target_rest @ up), 1e-300))
    R, t = part_motions(source_rest, T, labels, n_parts)
    back = np.einsum("nji,nj->ni", R[labels], T - t[labels])  # T = R S + t, so S ≈ Rᵀ (T − t)
    return -np.einsum("ij,ij->i", back - source_rest, vertex_normals(source_rest, faces))


def girth_groups(groups: list[ContactGroup], contacts: SourceContacts, source_rest: np.ndarray,
                 retreat: np.ndarray) -> set[str]:
    """The ids of the pose ``groups`` that are girth contacts: the median over the group's pairs of the two
    touching points' surface_retreat (``retreat`` (n,)) summed, over their gap in source_rest (n, 3), is
    GIRTH_RATIO or more. The pose brought those surfaces together by little more than the source's own
    thickness there: the target in the same pose would not touch."""
    found = set()
    for g in groups:
        if g.kind != "pose" or not len(g.pairs):
            continue
        vertex, faces, bary = contacts.pairs[g.pairs, 0], contacts.faces[g.pairs], contacts.bary[g.pairs]
        touched = np.einsum("mk,mkj->mj", bary, source_rest[faces])
        gap = np.sqrt(squared_norms(source_rest[vertex] - touched))
        opened = retreat[vertex] + np.einsum("mk,mk->m", bary, retreat[faces])
        if np.median(opened / np.maximum(gap, 1e-300)) >= GIRTH_RATIO:
            found.add(g.id)
    return found


def _patches(vertices: np.ndarray, links: np.ndarray, adjacency: sp.csr_matrix) -> tuple[np.ndarray, int]:
    """(len(vertices),) component of each vertex over the mesh edges among ``vertices`` and the (l, 2) vertex
    ``links`` among them; and the number of components."""
    local = adjacency[vertices][:, vertices].tocoo()
    index = {v: k for k, v in enumerate(vertices.tolist())}
    extra = [(index[a], index[b]) for a, b in links.tolist() if a in index and b in index]
    rows = np.r_[local.row, [a for a, _ in extra]].astype(np.int64)
    cols = np.r_[local.col, [b for _, b in extra]].astype(np.int64)
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(vertices),) * 2)
    count, component = connected_components(graph, directed=False)
    return component, count


def group_contacts(contacts: SourceContacts, morphology: np.ndarray, faces: np.ndarray, seg: Segmentation,
                   keep_morphology: bool = False, min_vertices: int = 1) -> list[ContactGroup]:
    """The contact groups of ``contacts`` (with its (c,) ``morphology`` flags, see morphology_pairs) on a
    mesh of ``faces``. Held: ground groups; pose groups of a part pair with ``min_vertices`` or more pose
    contact vertices in all (fewer are a graze: an arm hanging 1 cm from a belly comes within t by a vertex
    or two); morphology groups only with ``keep_morphology``. Sorted by id."""
    adjacency = vertex_adjacency(faces, len(seg.labels))
    names = seg.parts
    vertex = contacts.pairs[:, 0]
    own = seg.labels[vertex]
    other = seg.labels[contacts.faces[:, 0]] if len(vertex) else np.zeros(0, np.int64)
    keys = {}  # (part name, part name, kind) -> ([pair rows], [ground rows])
    for row, (a, b, m) in enumerate(zip(own.tolist(), other.tolist(), morphology.tolist())):
        pair = tuple(sorted((names[a], names[b])))
        keys.setdefault((*pair, "morphology" if m else "pose"), ([], []))[0].append(row)
    for row, a in enumerate(seg.labels[contacts.ground].tolist()):
        keys.setdefault((names[a], GROUND, "ground"), ([], []))[1].append(row)
    patches = {}  # (part name, part name) -> [(size, first vertex, kind, pair rows, ground rows)] of every kind
    held_pose = {}  # (part name, part name) -> whether the pair's pose groups are held
    for (a, b, kind), (pair_rows, ground_rows) in keys.items():
        pair_rows, ground_rows = np.array(pair_rows, np.int64), np.array(ground_rows, np.int64)
        if kind == "ground":
            members = contacts.ground[ground_rows]
            links = np.zeros((0, 2), np.int64)
        else:
            members = vertex[pair_rows]
            links = contacts.pairs[pair_rows]
            if kind == "pose":
                held_pose[(a, b)] = len(members) >= min_vertices
        component, count = _patches(members, links, adjacency)
        for c in range(count):
            mine = component == c
            patches.setdefault((a, b), []).append(
                (int(mine.sum()), int(members[mine].min()), kind,
                 pair_rows[mine] if kind != "ground" else np.zeros(0, np.int64),
                 ground_rows[mine] if kind == "ground" else np.zeros(0, np.int64)))
    groups = []
    for (a, b), found in patches.items():
        # numbered over the pair's patches of both kinds (a heavy body's thighs touch at rest and where the pose
        # closed them: one id each), largest first, ties by the smallest vertex index: the ids do not depend on
        # the component labels
        for k, (_, _, kind, pair_rows, ground_rows) in enumerate(sorted(found, key=lambda p: (-p[0], p[1], p[2]))):
            groups.append(ContactGroup(
                id=f"{a}~{b}:{k}", parts=(a, b), kind=kind, pairs=pair_rows, ground=ground_rows,
                held=keep_morphology if kind == "morphology" else kind == GROUND or held_pose[(a, b)]))
    return sorted(groups, key=lambda g: g.id)


def choose_groups(groups: list[ContactGroup], drop: list[str], keep: list[str],
                  field: str = "options.contacts") -> list[ContactGroup]:
    """``groups`` with the ones named in ``drop`` not held and those in ``keep`` held; a name is a group id
    or a ``"<part>~<part>"`` pair (either order) meaning all its groups. InputError(field + '.drop' or
    '.keep') names an unknown one, or one in both lists."""
    def selected(names: list[str], which: str) -> set[str]:
        ids = set()
        for name in names:
            a, _, b = name.partition(":")[0].partition("~")
            pair = "~".join(sorted((a, b))) if GROUND not in (a, b) else f"{b if a == GROUND else a}~{GROUND}"
            hits = [g.id for g in groups if g.id == name or (":" not in name and g.pair_name == pair)]
            if not hits:
                known = ", ".join(g.id for g in groups) or "none: this pose has no contacts"
                raise InputError(f"{field}.{which}", f"no contact group or part pair '{name}' (groups: {known})")
            ids.update(hits)
        return ids
    dropped, kept = selected(drop, "drop"), selected(keep, "keep")
    both = sorted(dropped & kept)
    if both:
        raise InputError(f"{field}.keep", f"contact group '{both[0]}' is both dropped and kept")
    return [replace(g, held=g.id in kept or (g.held and g.id not in dropped)) for g in groups]


def held_contacts(contacts: SourceContacts, groups: list[ContactGroup]) -> SourceContacts:
    """The part of ``contacts`` that the held ``groups`` cover (pairs and ground contacts, order kept)."""
    held = [g for g in groups if g.held]
    pairs = np.sort(np.concatenate([g.pairs for g in held] + [np.zeros(0, np.int64)]))
    ground = np.sort(np.concatenate([g.ground for g in held] + [np.zeros(0, np.int64)]))
    return SourceContacts(pairs=contacts.pairs[pairs], faces=contacts.faces[pairs], bary=contacts.bary[pairs],
                          ground=contacts.ground[ground])


def group_summaries(groups: list[ContactGroup], contacts: SourceContacts, pose: np.ndarray,
                    kept_pairs: np.ndarray | None = None, kept_ground: np.ndarray | None = None,
                    vertex_ids: bool = False) -> list[dict]:
    """JSON-ready groups: id, parts, kind, held, vertex count, centroid on ``pose`` (n, 3; its units) and,
    given the (c,) and (g,) kept flags of every contact, the fraction of the group kept; with ``vertex_ids``
    also the group's distinct contact vertices (sorted indices)."""
    out = []
    for g in groups:
        vertices = np.r_[contacts.pairs[g.pairs, 0], contacts.ground[g.ground]]
        item = {"id": g.id, "parts": list(g.parts), "kind": g.kind, "held": g.held, "vertices": int(len(vertices)),
                "centroid": [float(x) for x in pose[vertices].mean(axis=0)]}
        if kept_pairs is not None and kept_ground is not None:
            kept = np.r_[kept_pairs[g.pairs], kept_ground[g.ground]]
            item["kept_fraction"] = float(kept.mean())
        if vertex_ids:
            item["vertex_ids"] = np.unique(vertices).tolist()
        out.append(item)
    return out


def chosen_groups(contacts: SourceContacts, source_rest: np.ndarray, geo: PartGeometry, seg: Segmentation,
                  faces: np.ndarray, t: float, options: TransferOptions,
                  retreat: np.ndarray | None = None) -> list[ContactGroup]:
    """The groups of ``contacts`` (recorded on the pose) with what ``options`` hold: morphology_contacts
    and contacts' drop and keep lists; ``source_rest`` (n, 3) and ``t`` in the contacts' units. ``retreat``
    (n,): the target's surface_retreat, which makes girth contacts morphology ones (None: no target, none)."""
    morphology = morphology_pairs(contacts, source_rest, geo, seg.labels, t)
    keep_morphology = options.morphology_contacts == "keep"
    groups = group_contacts(contacts, morphology, faces, seg, keep_morphology, options.min_contact_vertices)
    if retreat is not None:
        girth = girth_groups(groups, contacts, source_rest, retreat)
        groups = [replace(g, kind="morphology", held=keep_morphology) if g.id in girth else g for g in groups]
    return choose_groups(groups, options.contacts.drop, options.contacts.keep)


def held_part_pairs(groups: list[ContactGroup], contacts: SourceContacts, labels: np.ndarray) -> np.ndarray:
    """(p, 2) part indices of the held part-to-part contacts (the ground ones left out): what the
    contact chains join."""
    rows = np.concatenate([g.pairs for g in groups if g.held] + [np.zeros(0, np.int64)])
    return np.unique(np.column_stack([labels[contacts.pairs[rows, 0]], labels[contacts.faces[rows, 0]]]), axis=0)
