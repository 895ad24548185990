"""A skinned, animated glTF/GLB as a source: its bind pose, its animation evaluated by linear blend skinning,
and a segmentation from its skin weights (solver.io.skin_segmentation).

- ``read_skinned(data, name, mesh=None)``: the file's skinned character (solver.io.gltf_scene.characters: every
  primitive bound to its skin, and the meshes under its joints), its bind pose where the scene puts it (node
  transforms and scale applied), its weights the JOINTS_n / WEIGHTS_n sets, its joints the skin's nodes with
  their parents in the node tree (the nearest ancestor that is a joint) and the inverse bind matrices; its UV
  seams welded (solver.io.weld).
- ``character_mesh(data, name)``: a glTF's character at rest on the file's own vertices (skinned or not).
- ``animation_times``, ``animated_trs``, ``joint_matrices``: an animation's times (every keyframe time of every
  channel, or a uniform grid at ``fps``), each node's local TRS interpolated as the sampler says (STEP, LINEAR
  with slerp for rotations, CUBICSPLINE), the joints' skinning matrices.
- ``skin_frames(skinned, joint_matrices, offsets)``: (F, n, 3) = Σ_j w_vj (G_j · IBM_j) (v + d_v), in numpy,
  with ``morph_offsets`` the skinned meshes' morph targets under the animation's weights (a skeletal result's
  correctives, a character's face shapes).
- ``skinned_sequence``: a skinned, animated glTF read as a sequence (solver.io.sequences.read_sequence).
- ``read_animated_source``, ``animated_source``: an animation skinned, with what was read and its warnings (a
  still animation), and the source's segmentation.

Errors are InputError naming the file: no skin (an unskinned mesh), a skin whose primitive has no weights,
joints outside the node tree or weighted to joints the skin does not have, several characters and no ``mesh``,
no animation, an unknown one, one with no keyframes or none that moves a joint.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial.transform import Rotation, Slerp

from solver.errors import InputError
from solver.limits import DEFAULT_LIMITS, InputLimits, check_frame_count, loads_json
from solver.io.gltf_scene import (GltfDocument, animation_index, characters, choose_character,
                                  local_trs, malformed, open_gltf, primitive_arrays, scene_geometry,
                                  transform_points)
from solver.io.joint_names import recognised_joint_parts
from solver.io.frames import FrameSequence
from solver.io.skin_segmentation import weight_segmentation
from solver.io.skinned_mesh import SkinnedMesh
from solver.io.weld import weld_seams
from solver.segmentation import load_segmentation



def _skin_sets(doc: GltfDocument, prim, n: int, J: int) -> sp.csr_matrix:
    """(n, J) weights of a skinned primitive from its JOINTS_n / WEIGHTS_n sets (unnormalised)."""
    name, rows, cols, vals = doc.name, [], [], []
    for k in range(8):  # JOINTS_0/WEIGHTS_0, JOINTS_1/WEIGHTS_1, ...
        j_acc = getattr(prim.attributes, f"JOINTS_{k}", None)
        w_acc = getattr(prim.attributes, f"WEIGHTS_{k}", None)
        if j_acc is None or w_acc is None:
            break
        Jk, Wk = doc.accessor(j_acc), doc.accessor(w_acc)
        if Jk.shape != Wk.shape or len(Jk) != n:
            raise InputError(name, f"JOINTS/WEIGHTS have {len(Jk)}/{len(Wk)} entries, the mesh {n} vertices")
        used = Wk > 0
        if (Jk[used] >= J).any() or (Jk < 0).any():
            v = int(np.argwhere(used & (Jk >= J))[0, 0])
            raise InputError(name, f"vertex {v} is weighted to joint {int(Jk[used].max())}, the skin has "
                                   f"{J} joints (joints outside the hierarchy)")
        r = np.nonzero(used)
        rows.append(r[0]), cols.append(Jk[r].astype(np.int64)), vals.append(Wk[r])
    if not rows:
        raise InputError(name, "its skin has no weights: the skinned primitive has no JOINTS_0/WEIGHTS_0")
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, J))


def influence_sets(weights: sp.csr_matrix, width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(joint indices (n, w) int32, weights (n, w) float32) of (n, J) skin ``weights``, the converse of
    _skin_sets: each vertex's influences in its row's order, unused slots joint 0 with weight 0; ``w`` its most
    influences a vertex, or ``width`` (the rows then have at most that many)."""
    weights = weights.tocsr()
    counts = np.diff(weights.indptr)
    width = width or max(int(counts.max()), 1)
    indices, values = np.zeros((weights.shape[0], width), np.int32), np.zeros((weights.shape[0], width), np.float32)
    row = np.repeat(np.arange(weights.shape[0]), counts)
    slot = np.arange(weights.nnz) - np.repeat(weights.indptr[:-1], counts)
    indices[row, slot], values[row, slot] = weights.indices, weights.data
    return indices, values


def _skinned_by(M: np.ndarray, weights: sp.csr_matrix, V: np.ndarray) -> np.ndarray:
    """(n, 3) linear blend skinning of ``V`` by (J, 4, 4) skinning matrices ``M``."""
    blended = (weights @ M[:, :3, :].reshape(len(M), 12)).reshape(-1, 3, 4)
    return np.einsum("nij,nj->ni", blended[:, :, :3], V) + blended[:, :, 3]


def read_skinned(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS, mesh: str | None = None
                 ) -> SkinnedMesh:
    """The skinned character of a .glb / .gltf (solver.io.gltf_scene.characters: every primitive bound to its
    skin, and the meshes parented under its joints), or the one ``mesh`` names; its bind pose in the scene's
    units, its seams welded. InputError naming ``name`` otherwise."""
    if not name.lower().endswith((".glb", ".gltf")):
        raise InputError(name, "an animated source must be a skinned .glb or .gltf")
    doc = open_gltf(data, name, limits)
    gltf, nodes = doc.gltf, doc.gltf.nodes or []
    found = [c for c in characters(doc) if c.skin is not None]
    if not found:
        raise InputError(name, "has no skin: an animated source must be a skinned glTF (a mesh node with a skin, "
                               "JOINTS_0/WEIGHTS_0 and a joint animation); per-frame meshes or morph targets go in "
                               "as source_frames")
    character = choose_character(doc, mesh)
    if character.skin is None:
        raise InputError(name, f"'{character.label}' has no skin: an animated source must be a skinned glTF")
    try:
        skin = gltf.skins[character.skin]
        joints = list(skin.joints or [])
        ibm = (doc.accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
               if skin.inverseBindMatrices is not None else np.tile(np.eye(4), (len(joints), 1, 1)))
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise malformed(name, "skin", exc) from None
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
        up = doc.parents[node]
        while up >= 0 and up not in index:
            up = doc.parents[up]
        parents[j] = index.get(up, -1)
    roots = [nodes[joints[j]].name or f"joint_{j}" for j in np.flatnonzero(parents < 0)]
    if len(roots) > 1:
        raise InputError(name, f"the skin's joints form {len(roots)} separate trees (roots {', '.join(roots[:5])}): "
                               "joints outside one hierarchy")
    world = doc.world_matrices()[0]
    rest_skinning = world[joints] @ ibm  # G_j IBM_j at the nodes' rest: the bind pose's placement in the scene
    binds, faces, sets, offset = [], [], [], 0
    for ref in character.primitives:
        P, F = primitive_arrays(doc, ref)
        if ref.joint is None:
            try:
                W = _skin_sets(doc, gltf.meshes[ref.mesh].primitives[ref.primitive], len(P), len(joints))
            except InputError:
                raise
            except (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
                raise malformed(name, "skin", exc) from None
        else:  # a mesh under a joint: weight 1 to it, its points where G_j IBM_j puts them at the node's rest place
            W = sp.csr_matrix((np.ones(len(P)), (np.arange(len(P)), np.full(len(P), ref.joint))),
                              shape=(len(P), len(joints)))
            P = transform_points(np.linalg.inv(rest_skinning[ref.joint]), transform_points(world[ref.node], P))
        binds.append(P), faces.append(F + offset), sets.append(W)
        offset += len(P)
    bind, weights = np.concatenate(binds), sp.vstack(sets).tocsr()
    total = np.asarray(weights.sum(axis=1)).ravel()
    if (total <= 0).all():
        raise InputError(name, "its skin has no weights: every vertex's WEIGHTS are zero")
    if (total <= 0).any():
        raise InputError(name, f"vertex {int(np.argmax(total <= 0))} has no skin weight (its WEIGHTS are all zero)")
    weights = (sp.diags(1.0 / total) @ weights).tocsr()  # glTF asks for unit sums; quantized weights are a little off
    if np.allclose(rest_skinning, np.eye(4), atol=1e-12):
        rest = bind.copy()  # bound where the nodes rest (no scale): the positions are the bind pose, exactly
    elif np.allclose(rest_skinning, rest_skinning[:1], atol=1e-9):
        rest = transform_points(rest_skinning[0], bind)  # one placement for all (a node scale): exact
    else:
        rest = _skinned_by(rest_skinning, weights, bind)
    weld = weld_seams(rest, np.concatenate(faces))
    names = [nodes[node].name or f"joint_{j}" for j, node in enumerate(joints)]
    return SkinnedMesh(name, weld.welded(rest), weld.faces, weights[weld.first], names, parents, ibm,
                       np.asarray(joints), weld.welded(bind), weld, character, doc)


def character_mesh(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS, mesh: str | None = None
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """(V (n, 3), F (m, 3), primitives) of the character of a .glb / .gltf at rest, on the file's own vertices
    (every primitive in order, seams not welded): a skinned one in its bind pose (read_skinned), an unskinned one
    under its nodes' transforms (gltf_scene.scene_geometry); in the scene's units."""
    doc = open_gltf(data, name, limits)
    character = choose_character(doc, mesh)
    if character.skin is None:
        V, F = scene_geometry(doc, character)
        return V, F, len(character.primitives)
    skinned = read_skinned(data, name, limits, mesh)
    return skinned.weld.unwelded(skinned.rest), skinned.weld.file_faces, len(character.primitives)


# -- animation ------------------------------------------------------------------------------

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
    doc, name = skinned.doc, skinned.name
    anim = doc.gltf.animations[animation_index(doc, animation)]
    label = f"animation {animation}" + (f" '{anim.name}'" if anim.name else "")
    try:
        times = [doc.accessor(anim.samplers[c.sampler].input)[:, 0] for c in anim.channels]
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise malformed(name, "animation", exc) from None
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
    animation's channels over it (animated_trs), composed down the node tree."""
    return skinning_matrices(skinned, animated_trs(skinned, times, animation))


def skinning_matrices(skinned: SkinnedMesh, trs: list) -> np.ndarray:
    """(F, J, 4, 4) skinning matrices G_j · IBM_j of every node's local (translation, rotation, scale) ``trs``
    (animated_trs's), composed down the node tree."""
    return skinned.doc.world_matrices(trs)[:, skinned.joint_nodes] @ skinned.inverse_bind[None]


def animated_trs(skinned: SkinnedMesh, times: np.ndarray, animation: int = 0) -> list:
    """Every node's local [translation (F, 3), rotation xyzw (F, 4), scale (F, 3)] at ``times`` (s): its rest
    TRS with the animation's channels over it, each interpolated as its sampler says."""
    doc, name = skinned.doc, skinned.name
    nodes, F = doc.gltf.nodes, len(times)
    trs = [[np.tile(x, (F, 1)) for x in local_trs(node)] for node in nodes]
    anim = doc.gltf.animations[animation]
    slot = {"translation": 0, "rotation": 1, "scale": 2}
    try:
        for c in anim.channels:
            if c.target.node is None or c.target.path not in slot:
                continue  # weights (morph targets) do not move joints
            sampler = anim.samplers[c.sampler]
            t = doc.accessor(sampler.input)[:, 0]
            v = doc.accessor(sampler.output)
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
        raise malformed(name, "animation", exc) from None
    return trs


def skin_frames(skinned: SkinnedMesh, matrices: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """(F, n, 3) linear blend skinning of the bind positions, moved by ``offsets`` (F, n, 3) (morph_offsets), by
    (F, J, 4, 4) skinning matrices."""
    if offsets is None:
        return np.stack([_skinned_by(M, skinned.weights, skinned.bind) for M in matrices])
    return np.stack([_skinned_by(M, skinned.weights, skinned.bind + d) for M, d in zip(matrices, offsets)])


def morph_offsets(skinned: SkinnedMesh, times: np.ndarray, animation: int = 0) -> np.ndarray | None:
    """(F, n, 3) bind-space offsets of the welded vertices at ``times`` (s) from the skinned meshes' morph
    targets (glTF applies them before skinning): each mesh's default weights (its node's, else its own) with
    the animation's weights channel of its node over them; None where no skinned mesh has a morph target.
    Meshes under a joint (moved rigidly) keep their shape."""
    doc, name = skinned.doc, skinned.name
    gltf, anim = doc.gltf, doc.gltf.animations[animation]
    total, offset, any_target = np.zeros((len(times), len(skinned.weld.of), 3)), 0, False
    try:
        for ref in skinned.character.primitives:
            mesh = gltf.meshes[ref.mesh]
            prim = mesh.primitives[ref.primitive]
            count = gltf.accessors[prim.attributes.POSITION].count
            targets = [t.get("POSITION") if isinstance(t, dict) else getattr(t, "POSITION", None)
                       for t in (prim.targets or [])]
            if ref.joint is None and targets:
                any_target = True
                weights = np.tile(np.asarray(getattr(gltf.nodes[ref.node], "weights", None) or mesh.weights or [0.0] * len(targets),
                                             np.float64)[:len(targets)], (len(times), 1))
                for c in anim.channels:
                    if c.target.node == ref.node and c.target.path == "weights":
                        sampler = anim.samplers[c.sampler]
                        t = doc.accessor(sampler.input)[:, 0]
                        per_key = 3 if sampler.interpolation == "CUBICSPLINE" else 1
                        v = doc.accessor(sampler.output).reshape(len(t) * per_key, -1)
                        weights = _interpolate(t, v, sampler.interpolation or "LINEAR", times, False)
                for k, target in enumerate(targets):
                    if target is not None and np.any(weights[:, k]):
                        total[:, offset:offset + count] += weights[:, k, None, None] * doc.accessor(target)[None]
            offset += count
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise malformed(name, "morph targets", exc) from None
    return skinned.weld.welded(total) if any_target else None


# a motion whose vertices all stay within this share of the character's size is reported as barely moving
STATIC_MOTION = 0.005


def read_animated_source(data: bytes, name: str, fps: float | None = None, limits: InputLimits = DEFAULT_LIMITS,
                         mesh: str | None = None, animation: str | None = None
                         ) -> tuple[SkinnedMesh, FrameSequence, dict]:
    """(the skinned mesh, an animation skinned: frames at its keyframes or at ``fps``, what was read: the
    skinned mesh's summary with the animation's name, the file's animations and warnings). ``mesh`` chooses
    the character (gltf_scene.choose_character), ``animation`` the animation by name or index (the first)."""
    skinned = read_skinned(data, name, limits, mesh)
    index = animation_index(skinned.doc, animation)
    times = animation_times(skinned, fps, index)
    check_frame_count(name, len(times), len(skinned.rest), limits)
    frames = skin_frames(skinned, joint_matrices(skinned, times, index), morph_offsets(skinned, times, index))
    if not np.isfinite(frames).all():
        raise InputError(name, "its skinned frames have non-finite coordinates")
    rate = fps
    if rate is None and len(times) > 1:
        step = float(np.median(np.diff(times)))
        rate = round(1.0 / step, 3) if step > 0 else None
    anims = skinned.doc.gltf.animations
    read = {**skinned.summary(), "animation": anims[index].name or f"animation {index}",
            "animations": [a.name or f"animation {k}" for k, a in enumerate(anims)], "frames": int(len(frames)),
            "warnings": []}
    size = float(np.ptp(skinned.rest, axis=0).max())
    motion = float(np.ptp(frames, axis=0).max()) if len(frames) > 1 else 0.0
    if motion <= STATIC_MOTION * size:
        read["warnings"].append(
            f"{name}: animation '{read['animation']}' barely moves: no vertex moves more than {motion:.3g} over its "
            f"{len(frames)} frame(s), {STATIC_MOTION:.1%} of the character's size {size:.3g} (a character-only "
            "download holds a still pose; choose another animation with --animation)")
    return skinned, FrameSequence(frames, rate, skinned.faces, read), read


def skinned_sequence(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> FrameSequence | None:
    """The frames of a glTF whose character is skinned and whose first animation moves its joints (a skeletal
    result, a skinned animated source) on the file's own vertices, at the animation's keyframes; None for any
    other glTF (solver.io.sequences then reads its morph targets)."""
    doc = open_gltf(data, name, limits)
    found = characters(doc)
    skins = [c for c in found if c.skin is not None]
    if len(skins) != 1 or not doc.gltf.animations:
        return None
    joints = set(doc.gltf.skins[skins[0].skin].joints or [])
    if not any(c.target.node in joints and c.target.path in ("translation", "rotation", "scale")
               for c in doc.gltf.animations[0].channels):
        return None
    skinned, frames, _ = read_animated_source(data, name, limits=limits,
                                              mesh=None if len(found) == 1 else skins[0].label)
    return FrameSequence(skinned.weld.unwelded(frames.frames), frames.fps, skinned.weld.file_faces, frames.read)


@dataclass
class AnimatedSource:
    """A skinned, animated source as the solver takes it."""
    rest: np.ndarray            # (n, 3) bind pose, welded
    faces: np.ndarray           # (m, 3)
    segmentation: object        # solver.segmentation.Segmentation
    frames: FrameSequence       # its ``read``: what was read (read_animated_source's), with how the parts were found
    skinned: SkinnedMesh

    @property
    def read(self) -> dict:
        return self.frames.read


def animated_source(data: bytes, name: str, fps: float | None = None, segmentation: bytes | None = None,
                    joint_parts: bytes | str | dict | None = None, limits: InputLimits = DEFAULT_LIMITS,
                    segmentation_source: str = "segmentation", joint_parts_source: str = "joint_parts",
                    mesh: str | None = None, animation: str | None = None) -> AnimatedSource:
    """A skinned, animated source: its bind pose, its frames (an animation's keyframes, or at ``fps``), and the
    segmentation JSON if given (labels for the file's vertices or the welded ones), else the skin weights' parts
    grouped by ``joint_parts`` (JSON {joint: part}), the skeleton's naming scheme or the hierarchy
    (weight_segmentation). ``mesh``, ``animation``: see read_animated_source."""
    if segmentation is not None and joint_parts is not None:
        raise InputError(joint_parts_source, f"give a {segmentation_source} or a joint -> part map, not both")
    skinned, frames, read = read_animated_source(data, name, fps, limits, mesh, animation)
    if segmentation is not None:
        seg_data, source = loads_json(segmentation, segmentation_source, "segmentation JSON"), segmentation_source
        labels = seg_data.get("labels") if isinstance(seg_data, dict) else None
        if isinstance(labels, list) and skinned.weld.seams and len(labels) == len(skinned.weld.of):
            seg_data = {**seg_data, "labels": [labels[int(v)] for v in skinned.weld.first]}  # for the file's
        read["parts_from"] = "segmentation"
    else:
        if isinstance(joint_parts, (bytes, str)):
            joint_parts = loads_json(joint_parts, joint_parts_source, "JSON object mapping joint names to parts")
        found = None if joint_parts is not None else recognised_joint_parts(skinned.joint_names)
        read["parts_from"] = "joint_parts" if joint_parts is not None else \
            f"joint names ({found[0]})" if found is not None else "skin weights by the hierarchy"
        seg_data, source = weight_segmentation(skinned, joint_parts, joint_parts_source), name
    seg = load_segmentation(seg_data, len(skinned.rest), skinned.faces, source=source)
    return AnimatedSource(skinned.rest, skinned.faces, seg, frames, skinned)
