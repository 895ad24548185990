"""A skinned, animated glTF/GLB as a source: its bind pose, its animation evaluated by linear blend skinning,
and a segmentation from its skin weights.

- ``read_skinned(data, name)``: the first mesh node with a skin. Its bind pose is the primitive's POSITION
  (the mesh as it was bound; the mesh node's own transform is ignored, as the glTF spec says for skinned
  meshes), its weights the JOINTS_n / WEIGHTS_n sets, its joints the skin's nodes with their parents in the
  node tree (the nearest ancestor that is a joint) and the inverse bind matrices.
- ``sample_animation(skinned, fps=None)``: the first animation's times (every keyframe time of every channel,
  or a uniform grid at ``fps`` from its first to its last keyframe), each node's local TRS interpolated as the
  sampler says (STEP, LINEAR with slerp for rotations, CUBICSPLINE), then the joints' world matrices.
- ``skin_frames(skinned, joint_matrices)``: (F, n, 3) = Σ_j w_vj (G_j · IBM_j) v, in numpy.
- ``weight_segmentation(skinned, joint_parts=None)``: each vertex to the part whose joints hold the largest
  sum of its weights (see ``hierarchy_groups`` for the default grouping of joints into parts), each part made
  one edge-connected region; a solver/segmentation dict.

Errors are InputError naming the file: no skin (an unskinned mesh), a skin whose primitive has no weights,
joints outside the node tree or weighted to joints the skin does not have, no animation or one with no
keyframes or none that moves a joint.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation, Slerp

from solver.errors import InputError
from solver.io.limits import DEFAULT_LIMITS, InputLimits
from solver.io.sequences import FrameSequence, _accessor, check_frame_count, load_gltf
from solver.segmentation import connected_labels, part_adjacency

# the least share of the skin's area a default part holds (hierarchy_groups): on anny's rig 1.5 % gives 26
# parts, each within one of the bundled 17 for 99.5 % of its vertices (2 %: 23 parts, 96.5 %; 3 %: 16, 90 %)
MIN_PART_AREA = 0.015


@dataclass
class SkinnedMesh:
    """The skinned mesh of a glTF file and what animating it needs."""
    name: str                       # the file, for errors
    rest: np.ndarray                # (n, 3) bind pose vertices, the file's units
    faces: np.ndarray               # (m, 3) int64
    weights: sp.csr_matrix          # (n, J) skin weights, rows summing to 1
    joint_names: list[str]          # (J,) node names (``joint_<k>`` for unnamed nodes)
    joint_parents: np.ndarray       # (J,) index of the parent joint, -1 for the root
    inverse_bind: np.ndarray        # (J, 4, 4) inverse bind matrices
    joint_nodes: np.ndarray         # (J,) node index of each joint
    gltf: object                    # the pygltflib document (nodes, animations)
    buffers: dict                   # decoded buffers by index (for the animation's accessors)


def _fail(name, what, exc):
    raise InputError(name, f"malformed glTF {what} ({type(exc).__name__}: {str(exc)[:200]})") from None


def _node_parents(gltf, name: str) -> np.ndarray:
    """(nodes,) parent node index of each node, -1 for roots; InputError for a node with two parents or a cycle."""
    parents = np.full(len(gltf.nodes or []), -1)
    for p, node in enumerate(gltf.nodes or []):
        for c in node.children or []:
            if not 0 <= c < len(parents):
                raise InputError(name, f"node {p} has child {c}, which is not a node")
            if parents[c] >= 0:
                raise InputError(name, f"node {c} has two parents ({parents[c]} and {p})")
            parents[c] = p
    for start in range(len(parents)):
        seen, node = 0, start
        while node >= 0:
            node, seen = parents[node], seen + 1
            if seen > len(parents):
                raise InputError(name, f"the node tree has a cycle through node {start}")
    return parents


def read_skinned(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> SkinnedMesh:
    """The first skinned mesh node of a .glb / .gltf (embedded buffers); InputError naming ``name`` otherwise."""
    if not name.lower().endswith((".glb", ".gltf")):
        raise InputError(name, "an animated source must be a skinned .glb or .gltf")
    gltf = load_gltf(data, name, limits)
    nodes = gltf.nodes or []
    skinned = next((i for i, n in enumerate(nodes) if n.mesh is not None and n.skin is not None), None)
    if skinned is None or not gltf.skins:
        raise InputError(name, "has no skin: an animated source must be a skinned glTF (a mesh node with a skin, "
                               "JOINTS_0/WEIGHTS_0 and a joint animation); per-frame meshes or morph targets go in "
                               "as source_frames")
    node_parents = _node_parents(gltf, name)
    buffers: dict = {}
    try:
        mesh, skin = gltf.meshes[nodes[skinned].mesh], gltf.skins[nodes[skinned].skin]
        prim = mesh.primitives[0]
        if prim.mode not in (None, 4):
            raise InputError(name, f"mesh {nodes[skinned].mesh}: primitive mode {prim.mode} is not triangles")
        rest = _accessor(gltf, prim.attributes.POSITION, name, buffers)
        faces = (_accessor(gltf, prim.indices, name, buffers)[:, 0].astype(np.int64).reshape(-1, 3)
                 if prim.indices is not None else np.arange(len(rest)).reshape(-1, 3))
        sets = []
        for k in range(8):  # JOINTS_0/WEIGHTS_0, JOINTS_1/WEIGHTS_1, ...
            j_acc = getattr(prim.attributes, f"JOINTS_{k}", None)
            w_acc = getattr(prim.attributes, f"WEIGHTS_{k}", None)
            if j_acc is None or w_acc is None:
                break
            sets.append((_accessor(gltf, j_acc, name, buffers), _accessor(gltf, w_acc, name, buffers)))
        joints = list(skin.joints or [])
        ibm = (_accessor(gltf, skin.inverseBindMatrices, name, buffers).reshape(-1, 4, 4).transpose(0, 2, 1)
               if skin.inverseBindMatrices is not None else np.tile(np.eye(4), (len(joints), 1, 1)))
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        _fail(name, "skin", exc)
    if not sets:
        raise InputError(name, "its skin has no weights: the skinned primitive has no JOINTS_0/WEIGHTS_0")
    if not joints:
        raise InputError(name, "its skin has no joints")
    bad = [j for j in joints if not 0 <= j < len(nodes)]
    if bad:
        raise InputError(name, f"skin joint {bad[0]} is not a node (joints outside the hierarchy)")
    if len(set(joints)) != len(joints) or len(ibm) != len(joints):
        raise InputError(name, f"the skin lists {len(joints)} joints, {len(set(joints))} distinct, with "
                               f"{len(ibm)} inverse bind matrices")
    # each joint's parent joint: its nearest ancestor in the node tree that is a joint
    index = {node: j for j, node in enumerate(joints)}
    parents = np.full(len(joints), -1)
    for j, node in enumerate(joints):
        up = node_parents[node]
        while up >= 0 and up not in index:
            up = node_parents[up]
        parents[j] = index.get(up, -1)
    roots = [nodes[joints[j]].name or f"joint_{j}" for j in np.flatnonzero(parents < 0)]
    if len(roots) > 1:
        raise InputError(name, f"the skin's joints form {len(roots)} separate trees (roots {', '.join(roots[:5])}): "
                               "joints outside one hierarchy")
    rows, cols, vals = [], [], []
    for J, W in sets:
        if J.shape != W.shape or len(J) != len(rest):
            raise InputError(name, f"JOINTS/WEIGHTS have {len(J)}/{len(W)} entries, the mesh {len(rest)} vertices")
        used = W > 0
        if (J[used] >= len(joints)).any() or (J < 0).any():
            v = int(np.argwhere(used & (J >= len(joints)))[0, 0])
            raise InputError(name, f"vertex {v} is weighted to joint {int(J[used].max())}, the skin has "
                                   f"{len(joints)} joints (joints outside the hierarchy)")
        r = np.nonzero(used)
        rows.append(r[0]), cols.append(J[r].astype(np.int64)), vals.append(W[r])
    weights = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                            shape=(len(rest), len(joints)))
    total = np.asarray(weights.sum(axis=1)).ravel()
    if (total <= 0).all():
        raise InputError(name, "its skin has no weights: every vertex's WEIGHTS are zero")
    if (total <= 0).any():
        raise InputError(name, f"vertex {int(np.argmax(total <= 0))} has no skin weight (its WEIGHTS are all zero)")
    weights = sp.diags(1.0 / total) @ weights  # glTF asks for unit sums; quantized weights are a little off
    names = [nodes[node].name or f"joint_{j}" for j, node in enumerate(joints)]
    return SkinnedMesh(name, rest, faces, weights.tocsr(), names, parents, ibm, np.asarray(joints), gltf, buffers)


# -- animation ------------------------------------------------------------------------------

def _local_trs(node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation (3,), rotation quaternion xyzw (4,), scale (3,)) of a node at rest."""
    if node.matrix is not None and len(node.matrix) == 16 and not np.allclose(node.matrix, np.eye(4).ravel()):
        M = np.asarray(node.matrix, float).reshape(4, 4).T  # glTF stores column-major
        s = np.linalg.norm(M[:3, :3], axis=0)
        return M[:3, 3].copy(), Rotation.from_matrix(M[:3, :3] / s).as_quat(), s
    return (np.asarray(node.translation if node.translation is not None else [0, 0, 0], float),
            np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], float),
            np.asarray(node.scale if node.scale is not None else [1, 1, 1], float))


def _interpolate(times: np.ndarray, values: np.ndarray, method: str, at: np.ndarray, rotation: bool) -> np.ndarray:
    """(len(at), width) values of one sampler at times ``at`` (clamped to its keyframes)."""
    at = np.clip(at, times[0], times[-1])
    if method == "CUBICSPLINE":
        values = values.reshape(len(times), 3, -1)
        if len(times) == 1:
            return np.repeat(values[:1, 1], len(at), 0)
        k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
        dt = times[k + 1] - times[k]
        s = ((at - times[k]) / np.where(dt > 0, dt, 1))[:, None]
        p0, m0 = values[k, 1], values[k, 2] * dt[:, None]
        p1, m1 = values[k + 1, 1], values[k + 1, 0] * dt[:, None]
        out = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0
               + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1)
        return out / np.linalg.norm(out, axis=1, keepdims=True) if rotation else out
    if method == "STEP" or len(times) == 1:
        # a sample at a key time computed in float64 may fall a rounding step before the float32 key time
        slack = 1e-6 * max(1.0, float(np.abs(times).max()))
        return values[np.clip(np.searchsorted(times, at + slack, side="right") - 1, 0, len(times) - 1)]
    if rotation:
        return Slerp(times, Rotation.from_quat(values))(at).as_quat()
    return np.stack([np.interp(at, times, values[:, c]) for c in range(values.shape[1])], axis=1)


def animation_times(skinned: SkinnedMesh, fps: float | None = None, animation: int = 0) -> np.ndarray:
    """Sorted times (s) to sample animation ``animation`` at: every keyframe time of its channels, or with ``fps``
    a uniform grid from its first keyframe to its last."""
    gltf, name = skinned.gltf, skinned.name
    anims = gltf.animations or []
    if not anims:
        raise InputError(name, "has no animation (an animated source needs one moving its joints)")
    anim = anims[animation]
    label = f"animation {animation}" + (f" '{anim.name}'" if anim.name else "")
    try:
        times = [_accessor(gltf, anim.samplers[c.sampler].input, name, skinned.buffers)[:, 0] for c in anim.channels]
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        _fail(name, "animation", exc)
    keys = np.unique(np.concatenate(times)) if times else np.zeros(0)
    if len(keys) == 0:
        raise InputError(name, f"{label} has no frames (no channel has keyframes)")
    if not np.isfinite(keys).all():
        raise InputError(name, f"{label} has non-finite keyframe times")
    joints = set(skinned.joint_nodes.tolist())
    if not any(c.target.node in joints and c.target.path in ("translation", "rotation", "scale")
               for c in anim.channels):
        raise InputError(name, f"{label} moves none of the skin's joints")
    if fps is None:
        return keys
    count = int(np.floor((keys[-1] - keys[0]) * fps + 1e-3)) + 1  # keeps a last key time rounded to float32
    return keys[0] + np.arange(count) / fps


def joint_matrices(skinned: SkinnedMesh, times: np.ndarray, animation: int = 0) -> np.ndarray:
    """(F, J, 4, 4) skinning matrices G_j(t) · IBM_j of the joints at ``times`` (s): each node's rest TRS with the
    animation's channels over it, composed down the node tree."""
    gltf, name = skinned.gltf, skinned.name
    nodes, F = gltf.nodes, len(times)
    trs = [[np.tile(x, (F, 1)) for x in _local_trs(node)] for node in nodes]
    anim = gltf.animations[animation]
    slot = {"translation": 0, "rotation": 1, "scale": 2}
    try:
        for c in anim.channels:
            if c.target.node is None or c.target.path not in slot:
                continue  # weights (morph targets) do not move joints
            sampler = anim.samplers[c.sampler]
            t = _accessor(gltf, sampler.input, name, skinned.buffers)[:, 0]
            v = _accessor(gltf, sampler.output, name, skinned.buffers)
            width = 4 if c.target.path == "rotation" else 3
            per_key = 3 if sampler.interpolation == "CUBICSPLINE" else 1
            if v.size != len(t) * per_key * width:
                raise InputError(name, f"animation {animation}: a {c.target.path} channel of node {c.target.node} "
                                       f"has {v.size} values for {len(t)} keyframes")
            trs[c.target.node][slot[c.target.path]] = _interpolate(
                t, v.reshape(len(t) * per_key, width), sampler.interpolation or "LINEAR", times,
                c.target.path == "rotation")
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        _fail(name, "animation", exc)
    parents = _node_parents(gltf, name)
    world: dict[int, np.ndarray] = {}

    def world_of(node: int) -> np.ndarray:
        if node not in world:
            t, q, s = trs[node]
            local = np.zeros((F, 4, 4))
            local[:, :3, :3] = Rotation.from_quat(q).as_matrix() * s[:, None, :]
            local[:, :3, 3], local[:, 3, 3] = t, 1.0
            world[node] = local if parents[node] < 0 else world_of(parents[node]) @ local
        return world[node]
    return np.stack([world_of(int(n)) for n in skinned.joint_nodes], axis=1) @ skinned.inverse_bind[None]


def skin_frames(skinned: SkinnedMesh, matrices: np.ndarray) -> np.ndarray:
    """(F, n, 3) linear blend skinning of the bind pose by (F, J, 4, 4) skinning matrices."""
    V = skinned.rest
    out = np.empty((len(matrices), len(V), 3))
    for k, M in enumerate(matrices):
        blended = (skinned.weights @ M[:, :3, :].reshape(len(M), 12)).reshape(-1, 3, 4)
        out[k] = np.einsum("nij,nj->ni", blended[:, :, :3], V) + blended[:, :, 3]
    return out


def read_animated_source(data: bytes, name: str, fps: float | None = None, limits: InputLimits = DEFAULT_LIMITS
                         ) -> tuple[SkinnedMesh, FrameSequence]:
    """(the skinned mesh, its first animation skinned: frames at its keyframes or at ``fps``)."""
    skinned = read_skinned(data, name, limits)
    times = animation_times(skinned, fps)
    check_frame_count(name, len(times), len(skinned.rest), limits)
    frames = skin_frames(skinned, joint_matrices(skinned, times))
    if not np.isfinite(frames).all():
        raise InputError(name, "its skinned frames have non-finite coordinates")
    rate = fps
    if rate is None and len(times) > 1:
        step = float(np.median(np.diff(times)))
        rate = round(1.0 / step, 3) if step > 0 else None
    return skinned, FrameSequence(frames, rate, skinned.faces)


# -- segmentation from the weights ----------------------------------------------------------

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


def weight_segmentation(skinned: SkinnedMesh, joint_parts: dict | None = None, source: str = "joint_parts",
                        min_share: float = MIN_PART_AREA) -> dict:
    """A solver segmentation {"parts", "labels", "parents", "root"} from the skin weights.

    Joints are grouped into parts by ``joint_parts`` ({joint name: part name}) if given, else by
    ``hierarchy_groups`` (parts named after their top joint). Each vertex goes to the part whose joints hold the
    largest sum of its weights, then ``connected_labels`` makes every part one region. A part's parent is the
    part of its top joint's parent joint; parts left with no vertex hand their children to their parent."""
    J = len(skinned.joint_names)
    if joint_parts is not None:
        group, parts = joint_part_map(skinned, joint_parts, source)
    else:
        V, F = skinned.rest, skinned.faces
        area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1) / 2
        vertex_area = np.bincount(F.ravel(), np.repeat(area / 3, 3), minlength=len(V))
        mass = np.asarray(skinned.weights.T @ vertex_area).ravel()
        group = hierarchy_groups(skinned.joint_parents, mass, min_share)
        parts = [skinned.joint_names[int(np.flatnonzero(group == g)[0])] for g in range(group.max() + 1)]
    grouping = sp.csr_matrix((np.ones(J), (np.arange(J), group)), shape=(J, len(parts)))
    summed = (skinned.weights @ grouping).toarray()
    labels = connected_labels(np.argmax(summed, axis=1), skinned.rest, skinned.faces)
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

    def kept(p):  # the nearest part at or above p that kept vertices
        while p not in present and p in parent:
            p = parent[p]
        return p
    if root not in present:
        raise InputError(skinned.name, f"the root joint's part '{parts[root]}' holds no vertex after the weights "
                                       "are summed: give a joint_parts map")
    kept_parts = sorted(present)
    compact = {p: k for k, p in enumerate(kept_parts)}
    labels = np.array([compact[p] for p in labels])
    seg = {"parts": [parts[p] for p in kept_parts], "labels": labels.tolist(), "root": parts[root],
           "parents": {parts[p]: parts[kept(parent[p])] for p in kept_parts if p != root}}
    touch = part_adjacency(skinned.faces, labels, len(kept_parts))
    if any(not touch[compact[p], compact[kept(parent[p])]] for p in kept_parts if p != root):
        del seg["parents"]  # a part apart from its joint parent: the solver infers the tree from which parts touch
    return seg


def animated_source(data: bytes, name: str, fps: float | None = None, segmentation: bytes | None = None,
                    joint_parts: bytes | str | dict | None = None, limits: InputLimits = DEFAULT_LIMITS,
                    segmentation_source: str = "segmentation", joint_parts_source: str = "joint_parts"):
    """(rest (n, 3), faces (m, 3), Segmentation, FrameSequence) of a skinned, animated source: its bind pose, its
    frames (at its keyframes, or at ``fps``), and the segmentation JSON if given, else the skin weights' parts
    grouped by ``joint_parts`` (JSON {joint: part}) or by the hierarchy (weight_segmentation)."""
    from solver.io.limits import loads_json
    from solver.segmentation import load_segmentation
    if segmentation is not None and joint_parts is not None:
        raise InputError(joint_parts_source, f"give a {segmentation_source} or a joint -> part map, not both")
    skinned, frames = read_animated_source(data, name, fps, limits)
    if segmentation is not None:
        seg_data, source = segmentation, segmentation_source
    else:
        if isinstance(joint_parts, (bytes, str)):
            joint_parts = loads_json(joint_parts, joint_parts_source, "JSON object mapping joint names to parts")
        seg_data, source = weight_segmentation(skinned, joint_parts, joint_parts_source), name
    seg = load_segmentation(seg_data, len(skinned.rest), skinned.faces, source=source)
    return skinned.rest, skinned.faces, seg, frames
