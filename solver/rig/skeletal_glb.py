"""A clip on the target's own skeleton written into the target's own file: its meshes, skin, joints, UVs and
materials as they are, with one animation (rotation keys on every joint, translation keys on the root joint)
and the corrective shapes as morph targets of the skinned meshes, their weights keyed.

The target's own animations are replaced by the clip (a viewer plays the first animation). A corrective is a
sparse accessor on the primitive's vertices it moves (glTF's sparse storage: indices and values only), or an
accessor of zeros where it moves none; existing morph targets keep their place and default weights.
"""
import numpy as np

from solver.errors import InputError
from solver.io.glb_buffer import GlbBuffer
from solver.io.gltf_scene import load_gltf
from solver.limits import DEFAULT_LIMITS, InputLimits

CLIP_NAME = "retargeted"
# bytes a vertex of a morph target costs stored dense (its offset)
DENSE_BYTES = 12


def index_type(count: int) -> tuple[type, int]:
    """(numpy dtype, glTF componentType) of the sparse indices into ``count`` vertices: the narrowest that holds
    them (a 16-bit index saves an eighth of a corrective on a character of under 65,536 vertices)."""
    import pygltflib as g
    return (np.uint16, g.UNSIGNED_SHORT) if count <= 1 << 16 else (np.uint32, g.UNSIGNED_INT)


def sparse_bytes(count: int) -> int:
    """Bytes a vertex of a morph target on ``count`` vertices costs stored sparse (its index and offset)."""
    return np.dtype(index_type(count)[0]).itemsize + DENSE_BYTES


def _zeros_accessor(count: int):
    """A VEC3 float accessor of ``count`` zeros (no buffer view: glTF reads it as zeros)."""
    import pygltflib as g
    return g.Accessor(componentType=g.FLOAT, count=count, type=g.VEC3, min=[0.0] * 3, max=[0.0] * 3, byteOffset=None)


def _sparse_accessor(buf: GlbBuffer, count: int, indices: np.ndarray, values: np.ndarray):
    """A VEC3 float accessor of ``count`` zeros but at ``indices`` (increasing), where it is ``values``."""
    import pygltflib as g
    dense_min = np.minimum(values.min(axis=0), 0.0) if len(indices) < count else values.min(axis=0)
    dense_max = np.maximum(values.max(axis=0), 0.0) if len(indices) < count else values.max(axis=0)
    dtype, component = index_type(count)
    sparse = g.Sparse(count=int(len(indices)),
                      indices=g.AccessorSparseIndices(bufferView=buf.view(indices.astype(dtype)),
                                                      componentType=component),
                      values=g.AccessorSparseValues(bufferView=buf.view(values.astype(np.float32))))
    return g.Accessor(componentType=g.FLOAT, count=count, type=g.VEC3, sparse=sparse, byteOffset=None,
                      min=[float(x) for x in dense_min], max=[float(x) for x in dense_max])


def _add_accessor(buf: GlbBuffer, accessor) -> int:
    buf.accessors.append(accessor)
    return len(buf.accessors) - 1


def skeletal_glb(data: bytes, name: str, skinned, result, fps: float,
                 limits: InputLimits = DEFAULT_LIMITS) -> bytes:
    """GLB bytes of the target file ``data`` (``name``; the character solver.io.skinning.read_skinned read as
    ``skinned``) with the clip of ``result`` (solver.rig.delivery.SkeletalResult) at ``fps``."""
    import pygltflib as g
    gltf = load_gltf(data, name, limits)
    if not name.lower().endswith(".glb"):
        try:
            gltf.convert_buffers(g.BufferFormat.BINARYBLOB)
        except Exception as exc:
            raise InputError(name, f"its buffers cannot be packed into one GLB ({type(exc).__name__}: {exc})") \
                from None
    if len(gltf.buffers or []) > 1:
        raise InputError(name, f"has {len(gltf.buffers)} buffers: a skeletal result is written into a one-buffer "
                               "GLB (re-export it as .glb, or use --rig-out vertex)")
    buf = GlbBuffer.extending(gltf) if gltf.buffers else GlbBuffer()
    trs, n_frames = result.joints.trs, len(result.frames)
    times = np.arange(n_frames, dtype=np.float32) / np.float32(fps)
    t_in = buf.add(times, g.SCALAR, g.FLOAT, None, minmax=True)
    samplers, channels = [], []

    def key(node: int, path: str, values: np.ndarray, acc_type: str) -> None:
        samplers.append(g.AnimationSampler(input=t_in, output=buf.add(values.astype(np.float32), acc_type, g.FLOAT),
                                           interpolation="LINEAR"))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                           target=g.AnimationChannelTarget(node=node, path=path)))
    for j, node in enumerate(skinned.joint_nodes):
        node = int(node)
        key(node, "rotation", trs[node][1], g.VEC4)
        if skinned.joint_parents[j] < 0:
            key(node, "translation", trs[node][0], g.VEC3)
    _add_correctives(gltf, buf, skinned, result.correctives, key)
    gltf.animations = [g.Animation(name=CLIP_NAME, samplers=samplers, channels=channels)]
    gltf.extras = {**(gltf.extras or {}), "fps": float(fps), "frames": int(n_frames)}
    buf.attach(gltf)
    return b"".join(gltf.save_to_bytes())


def _add_correctives(gltf, buf: GlbBuffer, skinned, correctives, key) -> None:
    """The correctives as morph targets of every skinned mesh they move, and a weights channel on its node."""
    import pygltflib as g
    if correctives.count == 0:
        return
    offset, by_mesh = 0, {}
    for ref in skinned.character.primitives:  # the file's vertices of each skinned primitive, as welded
        count = gltf.accessors[gltf.meshes[ref.mesh].primitives[ref.primitive].attributes.POSITION].count
        if ref.joint is None:  # (a mesh under a joint moves rigidly with it: no corrective)
            by_mesh.setdefault(ref.mesh, {"node": ref.node, "primitives": {}})["primitives"][ref.primitive] = \
                skinned.weld.of[offset:offset + count]
        offset += count
    for m, entry in by_mesh.items():
        welded = entry["primitives"]
        if not any(np.isin(of, correctives.vertices).any() for of in welded.values()):
            continue
        mesh = gltf.meshes[m]
        existing = len(mesh.primitives[0].targets or [])
        for p, prim in enumerate(mesh.primitives):
            count = gltf.accessors[prim.attributes.POSITION].count
            targets = list(prim.targets or [])
            for vertices, values in correctives.shapes:
                accessor = _zeros_accessor(count)
                if p in welded:
                    of = welded[p]
                    at = np.flatnonzero(np.isin(of, vertices))
                    shape = values[np.searchsorted(vertices, of[at])]
                    if len(at) * sparse_bytes(count) >= count * DENSE_BYTES:  # dense is smaller
                        dense = np.zeros((count, 3), np.float32)
                        dense[at] = shape
                        targets.append({"POSITION": buf.add(dense, g.VEC3, g.FLOAT, g.ARRAY_BUFFER, minmax=True)})
                        continue
                    if len(at):
                        accessor = _sparse_accessor(buf, count, at, shape)
                targets.append({"POSITION": _add_accessor(buf, accessor)})
            prim.targets = targets
        defaults = list(mesh.weights or [0.0] * existing)
        mesh.weights = defaults + [0.0] * correctives.count
        names = list((mesh.extras or {}).get("targetNames", [f"target_{k}" for k in range(existing)]))
        mesh.extras = {**(mesh.extras or {}),
                       "targetNames": names + [f"corrective_{k:02d}" for k in range(correctives.count)]}
        weights = np.concatenate([np.tile(np.asarray(defaults, np.float32), (len(correctives.weights), 1)),
                                  correctives.weights.astype(np.float32)], axis=1)
        key(entry["node"], "weights", weights.reshape(-1), g.SCALAR)
