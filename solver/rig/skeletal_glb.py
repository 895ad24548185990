"""A clip on the target's own skeleton written into the target's own file: its meshes, skin, joints, UVs and
materials as they are, with one animation (rotation keys on every joint, translation keys on the root joint)
and the corrective shapes as morph targets of the skinned meshes, their weights keyed.

The target's own animations are replaced by the clip (a viewer plays the first animation). A corrective is a
sparse accessor on the primitive's vertices it moves (glTF's sparse storage: indices and values only; the values
8- or 16-bit integers, KHR_mesh_quantization), or an accessor of zeros where it moves none; existing morph
targets keep their place and default weights.
"""
import numpy as np

from solver.errors import InputError
from solver.io.glb_buffer import GlbBuffer
from solver.io.gltf_scene import load_gltf
from solver.limits import DEFAULT_LIMITS, InputLimits
from solver.rig.correctives import BYTE, FLOAT, shape_scale

CLIP_NAME = "retargeted"
# KHR_mesh_quantization: morph target offsets as normalized 8- and 16-bit integers (three.js, Blender and the Khronos
# validator read it)
QUANTIZATION = "KHR_mesh_quantization"


def index_type(count: int) -> tuple[type, int]:
    """(numpy dtype, glTF componentType) of the sparse indices into ``count`` vertices: the narrowest that holds
    them (a 16-bit index saves a fifth of a corrective on a character of under 65,536 vertices)."""
    import pygltflib as g
    return (np.uint16, g.UNSIGNED_SHORT) if count <= 1 << 16 else (np.uint32, g.UNSIGNED_INT)


def _zeros_accessor(count: int):
    """A VEC3 float accessor of ``count`` zeros (no buffer view: glTF reads it as zeros)."""
    import pygltflib as g
    return g.Accessor(componentType=g.FLOAT, count=count, type=g.VEC3, min=[0.0] * 3, max=[0.0] * 3, byteOffset=None)


def _sparse_accessors(buf: GlbBuffer, count: int, shapes: list[tuple[np.ndarray, np.ndarray]], quantum: int
                      ) -> list:
    """One VEC3 accessor per (indices (c,) increasing, integer steps (c, 3)) of ``shapes`` on ``count``
    vertices, normalized 8-bit for ``quantum`` BYTE, 16-bit for SHORT, or the offsets as floats for FLOAT: zeros
    but at the indices, where it is the steps (each read as steps / quantum). All the shapes' indices are one
    buffer view and all their values another (a view per shape would cost more JSON than a small shape's
    offsets)."""
    import pygltflib as g
    dtype, component = index_type(count)
    values, value_component = {BYTE: (np.int8, g.BYTE), FLOAT: (np.float32, g.FLOAT)}.get(
        quantum, (np.int16, g.SHORT))
    index_view = buf.view(np.concatenate([at for at, _ in shapes]).astype(dtype))
    value_view = buf.view(np.concatenate([steps for _, steps in shapes]).astype(values))
    out, start = [], 0
    for at, steps in shapes:
        sparse = g.Sparse(count=int(len(at)),
                          indices=g.AccessorSparseIndices(bufferView=index_view, componentType=component,
                                                          byteOffset=start * np.dtype(dtype).itemsize),
                          values=g.AccessorSparseValues(bufferView=value_view,
                                                        byteOffset=start * 3 * np.dtype(values).itemsize))
        low, high = steps.min(axis=0), steps.max(axis=0)
        if len(at) < count:  # the range of the accessor read whole: its zeros too
            low, high = np.minimum(low, 0), np.maximum(high, 0)
        number = float if quantum == FLOAT else int
        out.append(g.Accessor(componentType=value_component, normalized=None if quantum == FLOAT else True,
                              count=count,
                              type=g.VEC3, sparse=sparse, byteOffset=None, min=[number(x) for x in low],
                              max=[number(x) for x in high]))
        start += len(at)
    return out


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
    """The correctives as morph targets of the skinned meshes they move (each mesh only the shapes that move one
    of its vertices), their offsets 8- or 16-bit integers (steps of each shape's scale, which its weight carries),
    and a weights channel on each mesh's node."""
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
    scales = np.array([1.0 if q == FLOAT else shape_scale(values)  # (what each shape's weight carries)
                       for (_, values), q in zip(correctives.shapes, correctives.quanta)])
    for m, entry in by_mesh.items():
        welded = entry["primitives"]
        hits = {(k, p): np.flatnonzero(np.isin(of, vertices))  # each shape's file vertices in each primitive
                for k, (vertices, _) in enumerate(correctives.shapes) for p, of in welded.items()}
        mine = [k for k in range(correctives.count) if any(len(hits[k, p]) for p in welded)]
        if not mine:
            continue
        mesh = gltf.meshes[m]
        existing = len(mesh.primitives[0].targets or [])
        for p, prim in enumerate(mesh.primitives):
            count = gltf.accessors[prim.attributes.POSITION].count
            moved = {}  # shape -> (its vertices in this primitive, their integer steps)
            for k in mine:
                vertices, values = correctives.shapes[k]
                at = hits.get((k, p), ())
                if len(at):
                    q, mine_values = correctives.quanta[k], values[np.searchsorted(vertices, welded[p][at])]
                    moved[k] = (at, mine_values if q == FLOAT else np.rint(mine_values / scales[k] * q))
            sparse = {}
            for q in np.unique(correctives.quanta):
                group = [k for k in moved if correctives.quanta[k] == q]
                if group:
                    sparse.update(zip(group, _sparse_accessors(buf, count, [moved[k] for k in group], q)))
            prim.targets = list(prim.targets or []) + [
                {"POSITION": _add_accessor(buf, sparse.get(k) or _zeros_accessor(count))} for k in mine]
        defaults = list(mesh.weights or [0.0] * existing)
        mesh.weights = defaults + [0.0] * len(mine)
        names = list((mesh.extras or {}).get("targetNames", [f"target_{k}" for k in range(existing)]))
        mesh.extras = {**(mesh.extras or {}), "targetNames": names + [f"corrective_{k:03d}" for k in mine]}
        weights = np.concatenate([np.tile(np.asarray(defaults, np.float32), (len(correctives.weights), 1)),
                                  (correctives.weights[:, mine] * scales[mine]).astype(np.float32)], axis=1)
        key(entry["node"], "weights", weights.reshape(-1), g.SCALAR)
    gltf.extensionsUsed = sorted(set(gltf.extensionsUsed or []) | {QUANTIZATION})
    gltf.extensionsRequired = sorted(set(gltf.extensionsRequired or []) | {QUANTIZATION})
