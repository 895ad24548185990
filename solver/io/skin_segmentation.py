"""A skinned character's segmentation from its skin weights: its joints grouped into parts (by a map, by the
naming scheme of its skeleton, or by the hierarchy), each vertex to the part whose joints hold most of its
weight, each part one region, the part tree from the joint tree.

Every function takes a solver.io.skinned_mesh.SkinnedMesh (its rest, faces, weights, joint names and parents).
"""
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from solver.errors import InputError
from solver.io.joint_names import recognised_joint_parts
from solver.io.skinned_mesh import SkinnedMesh
from solver.mesh import vertex_adjacency
from solver.segmentation import connected_labels, part_adjacency

# the least share of the skin's area a default part holds (hierarchy_groups): on anny's rig 1.5 % gives 26
# parts, each within one of the bundled 17 for 99.5 % of its vertices (2 %: 23 parts, 96.5 %; 3 %: 16, 90 %)
MIN_PART_AREA = 0.015


def hierarchy_groups(parents: np.ndarray, mass: np.ndarray, min_share: float = MIN_PART_AREA) -> np.ndarray:
    """(J,) group index of each joint: the default grouping of joints into parts.

    ``mass`` (J,): the skin area each joint carries, Σ_v w_vj a_v (a_v: a third of the area of the faces
    around v; area, not vertex counts, so a densely meshed face or hand does not weigh more than a leg).
    Every joint starts as its own group; the group carrying the least is merged into its parent's group (the
    group of its top joint's parent joint) until every group but the root's carries at least ``min_share`` of
    the whole. Fingers, toes and face joints (light) so join the hand, foot and head, and joints with no
    weight (end sites, helpers) their parent. A twist joint carrying as much as a limb segment stays a part of
    its own (anny's upperarm02, upperleg02): the hierarchy alone cannot tell it from an elbow. The groups are
    numbered by their top joint's order."""
    group = np.arange(len(parents))
    top = {j: j for j in range(len(parents))}  # group -> its top joint
    weight = {j: float(mass[j]) for j in range(len(parents))}
    total = float(mass.sum())
    while True:
        light = [g for g in weight if parents[top[g]] >= 0 and weight[g] < min_share * total]
        if not light:
            break
        g = min(light, key=lambda x: (weight[x], top[x]))
        into = int(group[parents[top[g]]])
        group[group == g] = into
        weight[into] += weight.pop(g)
        top.pop(g)
    order = {g: k for k, g in enumerate(sorted(top, key=lambda x: top[x]))}
    return np.array([order[g] for g in group])


def joint_areas(skinned: SkinnedMesh) -> np.ndarray:
    """(J,) the skin area (the rest's units squared) each joint carries: Σ_v w_vj a_v, a_v a third of the area
    of the faces around vertex v."""
    V, F = skinned.rest, skinned.faces
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1) / 2
    vertex_area = np.bincount(F.ravel(), np.repeat(area / 3, 3), minlength=len(V))
    return np.asarray(skinned.weights.T @ vertex_area).ravel()


def joint_part_map(skinned: SkinnedMesh, joint_parts: dict, source: str) -> tuple[np.ndarray, list[str]]:
    """((J,) part index per joint, part names) from a user's {joint name: part name}: a joint it does not name takes
    its nearest named ancestor's part; InputError (``source``) for a name that is not a joint of the skin or a
    root joint left without a part."""
    if not isinstance(joint_parts, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                                    for k, v in joint_parts.items()):
        raise InputError(source, "must be a JSON object mapping joint names to part names")
    index = {n: j for j, n in enumerate(skinned.joint_names)}
    unknown = [k for k in joint_parts if k not in index]
    if unknown:
        raise InputError(source, f"names {len(unknown)} joint(s) the skin does not have (joints outside the "
                                 f"hierarchy): {', '.join(repr(u) for u in unknown[:5])}")
    parts = list(dict.fromkeys(joint_parts.values()))
    part = np.full(len(index), -1)
    for name, p in joint_parts.items():
        part[index[name]] = parts.index(p)
    for j in range(len(part)):  # nearest named ancestor
        up = j
        while part[up] < 0 and skinned.joint_parents[up] >= 0:
            up = skinned.joint_parents[up]
        if part[up] < 0:
            raise InputError(source, f"joint '{skinned.joint_names[j]}' has no part: name its root joint "
                                     f"'{skinned.joint_names[up]}' or an ancestor")
        part[j] = part[up]
    return part, parts


def scheme_joint_parts(skinned: SkinnedMesh) -> dict | None:
    """{joint: part} of the skeleton's naming scheme (solver.io.joint_names), its root joint on the hips where
    the scheme does not name it; None for a skeleton of no known scheme."""
    found = recognised_joint_parts(skinned.joint_names)
    if found is None:
        return None
    mapping = dict(found[1])
    root = skinned.joint_names[int(np.flatnonzero(skinned.joint_parents < 0)[0])]
    mapping.setdefault(root, "hips")
    return mapping


def piece_labels(labels: np.ndarray, summed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) ``labels`` (n,) of a character made only of pieces (a robot of shells: its largest component lies in
    one part, so it is no skin), each connected component of ``faces`` (m, 3) given whole to the part that
    carries most of its weight, ``summed`` (n, k) each vertex's weight per part. On a character with a skin
    (its largest component spans parts) the labels are kept: connected_labels gave its pieces the part of the
    skin nearest them, which the solve moves them with."""
    count, comp = connected_components(vertex_adjacency(faces, len(labels)), directed=False)
    skin = np.bincount(comp[faces[:, 0]], minlength=count).argmax()
    if count == 1 or len(np.unique(labels[comp == skin])) > 1:
        return labels
    per_component = np.zeros((count, summed.shape[1]))
    np.add.at(per_component, comp, summed)
    return np.where(comp == skin, labels, np.argmax(per_component, axis=1)[comp])


def weight_segmentation(skinned: SkinnedMesh, joint_parts: dict | None = None, source: str = "joint_parts",
                        min_share: float = MIN_PART_AREA) -> dict:
    """A solver segmentation {"parts", "labels", "parents", "root"} from the skin weights.

    Joints are grouped into parts by ``joint_parts`` ({joint name: part name}) if given, else by the naming
    scheme of the skeleton where it is one the field uses (solver.io.joint_names: the bundled parts), else by
    ``hierarchy_groups`` (parts named after their top joint). Each vertex goes to the part whose joints hold the
    largest sum of its weights, then ``connected_labels`` makes every part one region. A part's parent is the
    part of its top joint's parent joint; parts left with no vertex hand their children to their parent (the
    root's: the highest part left becomes the root)."""
    J = len(skinned.joint_names)
    if joint_parts is None:
        joint_parts = scheme_joint_parts(skinned)
    if joint_parts is not None:
        group, parts = joint_part_map(skinned, joint_parts, source)
    else:
        group = hierarchy_groups(skinned.joint_parents, joint_areas(skinned), min_share)
        parts = [skinned.joint_names[int(np.flatnonzero(group == g)[0])] for g in range(group.max() + 1)]
    grouping = sp.csr_matrix((np.ones(J), (np.arange(J), group)), shape=(J, len(parts)))
    summed = (skinned.weights @ grouping).toarray()
    labels = piece_labels(connected_labels(np.argmax(summed, axis=1), skinned.rest, skinned.faces), summed,
                          skinned.faces)
    # the part tree from the joint tree: each part's parent is the part of the first joint above it in another part
    parent = {}
    for j in range(J):
        up = skinned.joint_parents[j]
        while up >= 0 and group[up] == group[j]:
            up = skinned.joint_parents[up]
        if up >= 0:
            parent.setdefault(int(group[j]), int(group[up]))
    root = int(group[np.flatnonzero(skinned.joint_parents < 0)[0]])
    present = set(np.unique(labels).tolist())

    def depth(p):
        return 0 if p not in parent else 1 + depth(parent[p])
    if root not in present:  # the root joint's part carries no vertex (a hips bone weighting nothing)
        root = min(present, key=lambda p: (depth(p), p))

    def kept(p):  # the nearest part at or above p that kept vertices, else the root
        while p not in present and p in parent:
            p = parent[p]
        return p if p in present else root
    kept_parts = sorted(present)
    compact = {p: k for k, p in enumerate(kept_parts)}
    labels = np.array([compact[p] for p in labels])
    seg = {"parts": [parts[p] for p in kept_parts], "labels": labels.tolist(), "root": parts[root],
           "parents": {parts[p]: parts[kept(parent[p])] for p in kept_parts if p != root}}
    touch = part_adjacency(skinned.faces, labels, len(kept_parts))
    # a part of separate pieces (a robot's shells) touches no other part: it hangs from its joint parent anyway
    if any(not touch[compact[p], compact[kept(parent[p])]] and touch[compact[p]].any()
           for p in kept_parts if p != root):
        del seg["parents"]  # a part apart from its joint parent: the solver infers the tree from which parts touch
    return seg
