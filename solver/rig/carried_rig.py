"""A rig for a target that has none: the skinned source's skeleton carried onto the target's own mesh through
the template's fit, so that a bare mesh (a scan, a sculpt, an OBJ) comes back rigged with the clip on it.

- Joints: the source's tree and names; each joint's rest position carried by the affine map that takes the
  template's vertices around it (weighted to it or its parent) onto the template fitted to the target: a joint
  stays inside the limb it turns, however the target's girth, length or rest turn differs. Rest rotations are
  the source's (world), scale 1, so the carried skeleton stands in the scene's units with no node scale.
- Weights: each target vertex takes the source's skin weights at the template point it sits on (the carry
  map's face and barycentric coordinates; the template's own vertices where the target is the template's
  mesh), smoothed over the target's surface where carried (SMOOTHING_STEPS), the MAX_INFLUENCES largest kept,
  summing to 1.
- The file: the target's mesh as read (its vertex order, UVs and material) with JOINTS_0/WEIGHTS_0, the
  joint nodes, a skin whose inverse bind matrices put the bind pose exactly at the target's rest.
"""
import numpy as np
import scipy.sparse as sp

# influences kept per vertex (one JOINTS_0/WEIGHTS_0 set, as engines read by default)
MAX_INFLUENCES = 4
# vertices around a joint (weighted to it or its parent), not all in a plane, for its local affine carry
MIN_AROUND = 12
# passes of averaging each vertex's weights with its neighbours' on the target: the template point a vertex sits
# on jumps where the two meshes' surfaces differ (an armpit, a crotch, another mesh's coarser triangles), and a
# weight that switches joint from one vertex to the next creases the skin when the joint bends
SMOOTHING_STEPS = 4


def carried_joints(source, template_rest: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    """(J, 4, 4) world rest matrices of ``source``'s joints (solver.io.skinned_mesh.SkinnedMesh) on the target: its
    rest rotations, each position carried by the affine map that best takes the template's vertices around the
    joint (skin-weighted to it or to its parent) from ``template_rest`` to ``fitted`` ((n, 3): the source's welded
    vertices, the template fitted to the target), so a joint keeps its place inside a limb that the target has
    thicker, longer or turned; a joint with too few vertices around it moves as its subtree's vertices do."""
    from solver.rig.joint_fit import descendants
    worlds = source.doc.world_matrices()[0][source.joint_nodes]
    parents = source.joint_parents
    W = source.weights.tocsc()
    below = (source.weights @ descendants(parents)).tocsc()                    # (n, J) subtree weights
    homogeneous = np.concatenate([template_rest, np.ones((len(template_rest), 1))], axis=1)
    out = np.tile(np.eye(4), (len(worlds), 1, 1))
    U, _, Vt = np.linalg.svd(worlds[:, :3, :3])                                # the rotations, scale dropped
    out[:, :3, :3] = U @ Vt
    for j in range(len(worlds)):
        around = W[:, j] + (W[:, parents[j]] if parents[j] >= 0 else 0)
        rows, w = around.nonzero()[0], np.asarray(around[around.nonzero()[0]].todense()).ravel()
        p = worlds[j, :3, 3]
        if len(rows) >= MIN_AROUND and np.linalg.matrix_rank(template_rest[rows] - template_rest[rows].mean(0),
                                                             tol=1e-6) == 3:
            A = np.linalg.lstsq(homogeneous[rows] * w[:, None], fitted[rows] * w[:, None], rcond=None)[0]  # (4, 3)
            out[j, :3, 3] = np.append(p, 1.0) @ A
            continue
        column = below[:, j]
        rows, w = column.nonzero()[0], np.asarray(column[column.nonzero()[0]].todense()).ravel()
        moved = (w @ (fitted[rows] - template_rest[rows])) / w.sum() if len(rows) else 0.0
        out[j, :3, 3] = p + moved
    return out


def smoothed_weights(weights: sp.csr_matrix, vertices: np.ndarray, faces: np.ndarray,
                     steps: int = SMOOTHING_STEPS) -> sp.csr_matrix:
    """(k, J) ``weights`` of the mesh (``vertices`` (k, 3), ``faces``) after ``steps`` passes of each vertex's
    weights averaged half with its neighbours' mean, over the surface with its seams welded (the copies of a
    vertex keep one weight, so the skin does not split along a UV seam); rows still sum to what they did."""
    from solver.io.weld import weld_seams
    from solver.mesh import vertex_adjacency
    weld = weld_seams(vertices, faces)
    A = vertex_adjacency(weld.faces, len(weld.first)).tocsr().astype(float)
    degree = np.asarray(A.sum(axis=1)).ravel()
    mean = sp.diags(np.where(degree > 0, 1.0 / np.maximum(degree, 1), 0.0)) @ A + sp.diags((degree == 0) * 1.0)
    W = weights.tocsr()[weld.first]
    for _ in range(steps):
        W = 0.5 * (W + mean @ W)
    return W.tocsr()[weld.of]


def carried_weights(source_weights: sp.csr_matrix, faces: np.ndarray, where, target_vertices: np.ndarray,
                    target_faces: np.ndarray) -> sp.csr_matrix:
    """(k, J) skin weights of the target's vertices (``target_vertices`` (k, 3), ``target_faces``): the source's
    (n, J) at the template point each sits on (``where``: solver.registration.carry.CarryMap on the template's
    ``faces``, then smoothed_weights; None: the target is the template's own vertices, which keep the source's
    weights as authored), the MAX_INFLUENCES largest of each, rows summing to 1."""
    if where is None:
        weights = source_weights.tocsr()
    else:
        k = len(where.face)
        corners = faces[where.face]                                             # (k, 3)
        at = sp.csr_matrix((where.bary.reshape(-1), (np.repeat(np.arange(k), 3), corners.reshape(-1))),
                           shape=(k, source_weights.shape[0]))
        weights = smoothed_weights(at @ source_weights, target_vertices, target_faces)
    dense = weights.toarray()
    keep = np.argsort(-dense, axis=1)[:, :MAX_INFLUENCES]
    kept = np.zeros_like(dense)
    np.put_along_axis(kept, keep, np.take_along_axis(dense, keep, axis=1), axis=1)
    kept = np.clip(kept, 0.0, None)
    return sp.csr_matrix(kept / kept.sum(axis=1, keepdims=True))


def rigged_glb(mesh_glb: bytes, names: list[str], parents: np.ndarray, worlds: np.ndarray,
               weights: sp.csr_matrix) -> bytes:
    """The one-mesh GLB ``mesh_glb`` (its first mesh node at the scene's root, no transform) with a skin:
    joints ``names`` under ``parents`` at world rest matrices ``worlds`` (J, 4, 4), its vertices weighted by
    (k, J) ``weights`` (at most four a vertex), bound where they are."""
    import pygltflib as g
    from scipy.spatial.transform import Rotation
    from solver.io.glb_buffer import GlbBuffer
    from solver.io.skinning import influence_sets
    gltf = g.GLTF2.load_from_bytes(mesh_glb)
    buf = GlbBuffer.extending(gltf)
    first = len(gltf.nodes)
    for j, name in enumerate(names):
        p = parents[j]
        local = worlds[j] if p < 0 else np.linalg.inv(worlds[p]) @ worlds[j]
        gltf.nodes.append(g.Node(name=name, translation=[float(x) for x in local[:3, 3]],
                                 rotation=[float(x) for x in Rotation.from_matrix(local[:3, :3]).as_quat()],
                                 children=[first + int(c) for c in np.flatnonzero(parents == j)] or None))
    root = first + int(np.flatnonzero(parents < 0)[0])
    gltf.scenes[gltf.scene or 0].nodes.append(root)
    inverse_bind = np.linalg.inv(worlds).astype(np.float32).transpose(0, 2, 1).reshape(len(names), 16)
    gltf.skins = [g.Skin(joints=list(range(first, first + len(names))), skeleton=root,
                         inverseBindMatrices=buf.add(inverse_bind, g.MAT4, g.FLOAT))]
    joints, values = influence_sets(weights, MAX_INFLUENCES)
    node = next(n for n in gltf.nodes if n.mesh is not None)
    node.skin = 0
    prim = gltf.meshes[node.mesh].primitives[0]
    prim.attributes.JOINTS_0 = buf.add(joints.astype(np.uint16), g.VEC4, g.UNSIGNED_SHORT, g.ARRAY_BUFFER)
    prim.attributes.WEIGHTS_0 = buf.add(values, g.VEC4, g.FLOAT, g.ARRAY_BUFFER)
    buf.attach(gltf)
    return b"".join(gltf.save_to_bytes())


def carried_rig(source, template_rest: np.ndarray, template_faces: np.ndarray, fitted: np.ndarray,
                target_vertices: np.ndarray, target_faces: np.ndarray, where=None, visual=None) -> bytes:
    """A GLB of the target's mesh (``target_vertices`` (k, 3), ``target_faces``, its ``visual``) rigged with
    ``source``'s skeleton (a SkinnedMesh whose welded vertices are the template ``template_rest`` (n, 3) with
    ``template_faces``), through ``fitted`` (n, 3), the template fitted to the target, and ``where`` (the target's
    vertices on it; None: they are the template's)."""
    from solver.io.meshes import mesh_bytes
    worlds = carried_joints(source, template_rest, fitted)
    weights = carried_weights(source.weights, template_faces, where, target_vertices, target_faces)
    return rigged_glb(mesh_bytes(target_vertices, target_faces, "glb", visual), source.joint_names,
                      source.joint_parents, worlds, weights)


def source_rig_carrier(source_data: bytes, source_name: str, inputs, target_fit, mesh: str | None = None,
                       limits=None):
    """What solver.rig.delivery.target_rig calls for a bare target: ``carry()``, the GLB of the target of
    ``inputs`` (solver.io.transfer_inputs.TransferInputs, the template the skinned source file ``source_data`` gives,
    its character ``mesh``) rigged with that source's skeleton through ``target_fit`` (None: the target is the
    template's mesh)."""
    def carry() -> bytes:
        from solver.registration.target import output_mesh
        from solver.limits import DEFAULT_LIMITS
        from solver.io.skinning import read_skinned
        source = read_skinned(source_data, source_name, limits or DEFAULT_LIMITS, mesh)
        fitted = inputs.target_rest if target_fit is None else target_fit.fit.vertices
        V, F, visual = output_mesh(fitted, inputs, target_fit)
        return carried_rig(source, inputs.source_rest, inputs.faces, fitted, V, F,
                           None if target_fit is None else target_fit.where, visual)
    return carry
