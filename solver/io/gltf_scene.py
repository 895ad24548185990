"""A glTF/GLB file as the character it holds: the one reader of a glTF document's structure that every glTF
reader and writer of the solver goes through.

- ``load_gltf(data, name, limits)``: the pygltflib document, every accessor checked against its buffer first.
- ``GltfDocument``: the document with its decoded buffers (``accessor``), its node tree (``parents``), the nodes
  its scene uses, and the nodes' rest transforms (``world_matrices``).
- ``characters(doc)``: what the file holds as characters. A skinned character is every triangle primitive bound
  to one skin, plus the unskinned meshes parented under one of its joints (a helmet on the head bone, moving
  rigidly with it); with no skin, one character of every mesh the scene's nodes use, each under its node's
  transform. Meshes no node of the scene uses are ignored (exporters leave them behind).
- ``choose_character(doc, mesh)``: the one character, or the one ``mesh`` names (a skin, mesh or node name);
  InputError listing them when the file holds several and ``mesh`` is None.
- ``scene_geometry(doc, character)``: (V (n, 3), F (m, 3)) of an unskinned character, node transforms (and so
  a centimetre model's 0.01 scale) applied.
- ``animation_index(doc, animation)``: the animation an index or name picks, InputError listing the names.
"""
import base64
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from solver.errors import InputError
from solver.io.glb_buffer import ACCESSOR_WIDTH
from solver.limits import DEFAULT_LIMITS, InputLimits
from solver.io.gltf_checks import check_gltf

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_CAUGHT = (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError)


def load_gltf(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS):
    """The pygltflib document of a .glb (by ``name``'s extension) or .gltf, every accessor checked against its
    buffer and the limits before any is read; InputError naming ``name`` otherwise."""
    from pygltflib import GLTF2
    check_gltf(data, name, limits)
    try:
        return GLTF2.load_from_bytes(data) if name.lower().endswith(".glb") else \
            GLTF2.gltf_from_json(data.decode("utf-8"))
    except Exception as exc:
        raise InputError(name, f"not a readable glTF file ({type(exc).__name__}: {exc})") from None


def malformed(name: str, what: str, exc: Exception) -> InputError:
    """The InputError of a glTF whose ``what`` (skin, animation, accessors) could not be read."""
    return InputError(name, f"malformed glTF {what} ({type(exc).__name__}: {str(exc)[:200]})")


def _buffer_bytes(gltf, index: int, name: str) -> bytes:
    buf = gltf.buffers[index]
    if buf.uri is None:
        blob = gltf.binary_blob()
        if blob is None:
            raise InputError(name, "its buffer has no data (no GLB binary chunk)")
        return blob
    if buf.uri.startswith("data:"):
        return base64.b64decode(buf.uri.split(",", 1)[1])
    raise InputError(name, f"refers to an external buffer '{buf.uri}': upload a .glb or a .gltf with embedded buffers")


def read_accessor(gltf, index: int, name: str, buffers: dict) -> np.ndarray:
    """The accessor's data as a (count, width) float64 array (normalized integers mapped to [0, 1] / [-1, 1]);
    ``buffers`` caches the decoded buffers by index."""
    acc = gltf.accessors[index]
    dtype = np.dtype(_COMPONENTS[acc.componentType])
    width = ACCESSOR_WIDTH[acc.type]

    def view_array(view_index, offset, count, dt, w):
        view = gltf.bufferViews[view_index]
        if view.buffer not in buffers:
            buffers[view.buffer] = _buffer_bytes(gltf, view.buffer, name)
        raw = buffers[view.buffer]
        start = (view.byteOffset or 0) + (offset or 0)
        stride = view.byteStride or dt.itemsize * w
        if count and start + stride * (count - 1) + dt.itemsize * w > len(raw):
            raise InputError(name, f"accessor {index} reads past the end of its buffer")
        arr = np.ndarray((count, w), dtype=dt, buffer=raw, offset=start, strides=(stride, dt.itemsize))
        return arr.astype(np.float64)

    if acc.bufferView is not None:
        out = view_array(acc.bufferView, acc.byteOffset, acc.count, dtype, width)
    else:  # no data: zeros (check_gltf held the count to the limits)
        out = np.zeros((acc.count, width))
    if acc.sparse is not None and acc.sparse.count:
        s = acc.sparse
        idx = view_array(s.indices.bufferView, s.indices.byteOffset, s.count,
                         np.dtype(_COMPONENTS[s.indices.componentType]), 1)[:, 0].astype(np.int64)
        out = out.copy()
        out[idx] = view_array(s.values.bufferView, s.values.byteOffset, s.count, dtype, width)
    if acc.normalized and dtype.kind in "iu":
        info = np.iinfo(dtype)
        out = np.maximum(out / info.max, -1.0)
    return out


def node_parents(gltf, name: str) -> np.ndarray:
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


def local_trs(node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation (3,), rotation quaternion xyzw (4,), scale (3,)) of a node at rest."""
    if node.matrix is not None and len(node.matrix) == 16 and not np.allclose(node.matrix, np.eye(4).ravel()):
        M = np.asarray(node.matrix, float).reshape(4, 4).T  # glTF stores column-major
        s = np.linalg.norm(M[:3, :3], axis=0)
        return M[:3, 3].copy(), Rotation.from_matrix(M[:3, :3] / s).as_quat(), s
    return (np.asarray(node.translation if node.translation is not None else [0, 0, 0], float),
            np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], float),
            np.asarray(node.scale if node.scale is not None else [1, 1, 1], float))


@dataclass
class GltfDocument:
    """A loaded glTF file: the pygltflib document, its decoded buffers, its node tree."""
    name: str                   # the file, for errors
    gltf: object                # the pygltflib document
    parents: np.ndarray         # (nodes,) parent node, -1 for roots
    buffers: dict = field(default_factory=dict)

    def accessor(self, index: int) -> np.ndarray:
        return read_accessor(self.gltf, index, self.name, self.buffers)

    def scene_nodes(self) -> set[int]:
        """The nodes of the file's scene (``scene``, else the first; every node where it has no scenes)."""
        gltf = self.gltf
        if not gltf.scenes:
            return set(range(len(gltf.nodes or [])))
        scene = gltf.scenes[gltf.scene if gltf.scene is not None and 0 <= gltf.scene < len(gltf.scenes) else 0]
        found, todo = set(), list(scene.nodes or [])
        while todo:
            n = todo.pop()
            if 0 <= n < len(gltf.nodes) and n not in found:
                found.add(n)
                todo.extend(gltf.nodes[n].children or [])
        return found

    def world_matrices(self, trs: list | None = None) -> np.ndarray:
        """(F, nodes, 4, 4) world matrices from each node's local (translation (F, 3), rotation xyzw (F, 4),
        scale (F, 3)) in ``trs`` (default: the rest TRS, F = 1), composed down the node tree."""
        nodes = self.gltf.nodes or []
        if trs is None:
            trs = [[x[None] for x in local_trs(node)] for node in nodes]
        F = len(trs[0][0]) if trs else 1
        world = np.zeros((F, len(nodes), 4, 4))
        done = np.zeros(len(nodes), bool)

        def visit(n: int) -> None:
            if done[n]:
                return
            t, q, s = trs[n]
            local = np.zeros((F, 4, 4))
            local[:, :3, :3] = Rotation.from_quat(q).as_matrix() * s[:, None, :]
            local[:, :3, 3], local[:, 3, 3] = t, 1.0
            p = self.parents[n]
            if p >= 0:
                visit(p)
                local = world[:, p] @ local
            world[:, n], done[n] = local, True
        for n in range(len(nodes)):
            visit(n)
        return world


def open_gltf(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> GltfDocument:
    """The GltfDocument of a .glb / .gltf file's bytes (load_gltf, then its node tree checked)."""
    gltf = load_gltf(data, name, limits)
    return GltfDocument(name, gltf, node_parents(gltf, name))


@dataclass
class PrimitiveRef:
    """One triangle primitive of a character: which node draws which mesh's which primitive."""
    node: int
    mesh: int
    primitive: int
    label: str                  # the mesh's name (or its node's, or "mesh <k>")
    joint: int | None = None    # a mesh under a joint and not skinned: the skin joint (index in skin.joints)


@dataclass
class Character:
    """What a file holds as one character: a skin and its primitives, or (skin None) the scene's meshes."""
    label: str
    skin: int | None
    primitives: list[PrimitiveRef]
    ignored: list[str] = field(default_factory=list)  # meshes of the file that are not this character's

    def summary(self) -> str:
        meshes = list(dict.fromkeys(p.label for p in self.primitives))
        return f"'{self.label}' ({len(meshes)} mesh{'es' if len(meshes) != 1 else ''}: {', '.join(meshes[:6])})"


def _is_triangles(prim) -> bool:
    return prim.mode in (None, 4) and prim.attributes.POSITION is not None


def _mesh_label(gltf, node: int) -> str:
    n = gltf.nodes[node]
    return gltf.meshes[n.mesh].name or n.name or f"mesh {n.mesh}"


def characters(doc: GltfDocument) -> list[Character]:
    """The characters of the file's scene (see the module's doc), skinned ones first in skin order."""
    gltf = doc.gltf
    nodes, used = gltf.nodes or [], doc.scene_nodes()
    mesh_nodes = [n for n in sorted(used) if nodes[n].mesh is not None and 0 <= nodes[n].mesh < len(gltf.meshes or [])]
    found, claimed = [], set()
    for s, skin in enumerate(gltf.skins or []):
        joints = {int(j): k for k, j in enumerate(skin.joints or [])}
        prims = [PrimitiveRef(n, nodes[n].mesh, k, _mesh_label(gltf, n))
                 for n in mesh_nodes if nodes[n].skin == s
                 for k, p in enumerate(gltf.meshes[nodes[n].mesh].primitives or []) if _is_triangles(p)]
        if not prims:
            continue
        claimed.update(p.node for p in prims)
        for n in mesh_nodes:  # unskinned meshes under one of the skin's joints move rigidly with it
            if nodes[n].skin is not None or n in claimed:
                continue
            up = doc.parents[n]
            while up >= 0 and up not in joints:
                up = doc.parents[up]
            if up >= 0:
                claimed.add(n)
                prims += [PrimitiveRef(n, nodes[n].mesh, k, _mesh_label(gltf, n), joints[up])
                          for k, p in enumerate(gltf.meshes[nodes[n].mesh].primitives or []) if _is_triangles(p)]
        found.append(Character(skin.name or prims[0].label, s, prims))
    loose = [n for n in mesh_nodes if n not in claimed and nodes[n].skin is None]
    if not found and loose:
        prims = [PrimitiveRef(n, nodes[n].mesh, k, _mesh_label(gltf, n))
                 for n in loose for k, p in enumerate(gltf.meshes[nodes[n].mesh].primitives or []) if _is_triangles(p)]
        if prims:
            found.append(Character(doc.name, None, prims))
    elif found:
        for c in found:
            c.ignored = [_mesh_label(gltf, n) for n in loose]
    return found


def choose_character(doc: GltfDocument, mesh: str | None = None, option: str = "--mesh") -> Character:
    """The file's one character, or the one ``mesh`` names (its skin's name, or one of its meshes' or nodes'
    names); InputError naming the file (listing what it holds) otherwise. ``option``: how the user names it."""
    found = characters(doc)
    if not found:
        raise InputError(doc.name, "contains no triangle mesh that its scene uses")
    if mesh is None:
        if len(found) > 1:
            raise InputError(doc.name, f"holds {len(found)} characters: {'; '.join(c.summary() for c in found)}; "
                                       f"choose one with {option} NAME")
        return found[0]
    nodes = doc.gltf.nodes
    for c in found:
        if mesh == c.label or any(mesh in (p.label, nodes[p.node].name) for p in c.primitives):
            return c
    raise InputError(doc.name, f"{option} '{mesh}' names no character of the file; it holds "
                               f"{'; '.join(c.summary() for c in found)}")


def primitive_arrays(doc: GltfDocument, ref: PrimitiveRef) -> tuple[np.ndarray, np.ndarray]:
    """(positions (k, 3) in the mesh's own space, faces (m, 3) int64 into them) of one primitive."""
    prim = doc.gltf.meshes[ref.mesh].primitives[ref.primitive]
    try:
        V = doc.accessor(prim.attributes.POSITION)
        F = (doc.accessor(prim.indices)[:, 0].astype(np.int64).reshape(-1, 3) if prim.indices is not None
             else np.arange(len(V) - len(V) % 3).reshape(-1, 3))
    except InputError:
        raise
    except _CAUGHT as exc:
        raise malformed(doc.name, f"mesh {ref.mesh}", exc) from None
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise InputError(doc.name, f"mesh '{ref.label}': face index {int(F.max())} is out of range for its "
                                   f"{len(V)} vertices")
    return V, F


def transform_points(M: np.ndarray, V: np.ndarray) -> np.ndarray:
    """(n, 3) points ``V`` under the 4x4 matrix ``M``."""
    return V @ M[:3, :3].T + M[:3, 3]


def scene_geometry(doc: GltfDocument, character: Character) -> tuple[np.ndarray, np.ndarray]:
    """(V (n, 3) in the scene's units, F (m, 3)) of an unskinned character: its primitives in order, each under
    its node's world transform."""
    world = doc.world_matrices()[0]
    parts = [primitive_arrays(doc, ref) for ref in character.primitives]
    offsets = np.cumsum([0] + [len(V) for V, _ in parts])
    V = np.concatenate([transform_points(world[ref.node], Vp) for ref, (Vp, _) in zip(character.primitives, parts)])
    F = np.concatenate([Fp + o for (_, Fp), o in zip(parts, offsets)])
    return V, F


def animation_index(doc: GltfDocument, animation: int | str | None = None, option: str = "--animation") -> int:
    """The index of the animation ``animation`` names (its name, or an index; None: the first); InputError
    naming the file and listing its animations otherwise."""
    anims = doc.gltf.animations or []
    if not anims:
        raise InputError(doc.name, "has no animation (an animated source needs one moving its joints)")
    names = [a.name or f"animation {k}" for k, a in enumerate(anims)]
    if animation is None:
        return 0
    if isinstance(animation, int) or (isinstance(animation, str) and animation.isdigit() and animation not in names):
        k = int(animation)
        if 0 <= k < len(anims):
            return k
    elif animation in names:
        return names.index(animation)
    raise InputError(doc.name, f"{option} '{animation}' is not one of its {len(anims)} animations: "
                               f"{', '.join(repr(n) for n in names[:20])}")
