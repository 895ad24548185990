"""A clip on the target's own skeleton as UsdSkel (usd-core): the ``result.usdc`` of a skeletal result.

``/Result`` is a SkelRoot holding ``Skeleton`` (the target's joints, their paths the joint tree, bind and rest
transforms from the file), ``Skeleton/Anim`` (a SkelAnimation: every joint's local translation, rotation and
scale per time code, the corrective shapes' weights) and ``Mesh``: the target's own vertices and faces at
rest (UVs as ``primvars:st``), bound to the skeleton (``primvars:skel:jointIndices`` / ``jointWeights``,
vertex interpolation) with one BlendShape prim per corrective (sparse: ``pointIndices`` and ``offsets``).
UsdSkel applies blend shapes to the rest points before skinning, as glTF applies morph targets, so
``UsdSkel.SkinningQuery`` and a blend-shape query reproduce the delivered frames. Y up, metres, time codes
0 .. F-1 at the clip's frame rate, as solver.io.usd.
"""
import numpy as np


def joint_paths(names: list[str], parents: np.ndarray) -> list[str]:
    """UsdSkel joint tokens: each joint's path from the root joint (names made valid prim names, unique)."""
    from pxr import Tf
    used: set[str] = set()
    own = []
    for name in names:
        token = Tf.MakeValidIdentifier(name)
        while token in used:
            token += "_"
        used.add(token)
        own.append(token)
    paths: list[str | None] = [None] * len(names)

    def path(j: int) -> str:
        if paths[j] is None:
            paths[j] = own[j] if parents[j] < 0 else f"{path(parents[j])}/{own[j]}"
        return paths[j]
    return [path(j) for j in range(len(names))]


def _local_transforms(worlds: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(..., J, 4, 4) each joint's transform in its parent joint's frame (the root's in the skeleton's, the
    scene's) from world matrices (..., J, 4, 4)."""
    out = worlds.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            out[..., j, :, :] = np.linalg.inv(worlds[..., p, :, :]) @ worlds[..., j, :, :]
    return out


def _trs(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translations (..., 3), rotations as quaternions w, x, y, z (..., 4), scales (..., 3)) of (..., 4, 4)."""
    from scipy.spatial.transform import Rotation
    linear = M[..., :3, :3]
    scale = np.linalg.norm(linear, axis=-2)
    U, _, Vt = np.linalg.svd(linear / scale[..., None, :])
    xyzw = Rotation.from_matrix((U @ Vt).reshape(-1, 3, 3)).as_quat().reshape(*M.shape[:-2], 4)
    return M[..., :3, 3], np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1), scale


def _matrices(M: np.ndarray):
    """A Vt.Matrix4dArray of (J, 4, 4) column-vector matrices (USD's are row-vector: transposed)."""
    from pxr import Gf, Vt
    return Vt.Matrix4dArray([Gf.Matrix4d(*m.T.reshape(-1).tolist()) for m in M])


def skeletal_usd(skinned, result, fps: float, uvs: np.ndarray | None = None) -> bytes:
    """.usdc bytes of ``result`` (solver.rig.delivery.SkeletalResult) on ``skinned`` (its
    solver.io.skinned_mesh.SkinnedMesh) at ``fps``; ``uvs`` (k, 2) per file vertex, if any."""
    from pxr import Gf, Usd, UsdSkel, Vt
    from solver.io.skinning import influence_sets
    from solver.io.usd import define_mesh, set_clip_time, written_stage
    doc, weld, parents = skinned.doc, skinned.weld, skinned.joint_parents
    rest = doc.world_matrices()[0]                                                  # (nodes, 4, 4)
    rest_worlds = rest[skinned.joint_nodes]                                          # (J, 4, 4)
    worlds = doc.world_matrices(result.joints.trs)[:, skinned.joint_nodes]         # (F, J, 4, 4)
    # the skeleton and the mesh sit under the root joint's parent node (a centimetre rig's 0.01 scale stays a
    # double-precision prim transform, not a half-precision joint scale); the points are the bind positions where
    # the rest pose puts them (one placement for all joints, as exporters write it), else as bound
    root = int(skinned.joint_nodes[np.flatnonzero(parents < 0)[0]])
    above = rest[doc.parents[root]] if doc.parents[root] >= 0 else np.eye(4)
    below = np.linalg.inv(above)
    rest_skinning = rest_worlds @ skinned.inverse_bind
    common = rest_skinning[0] if np.allclose(rest_skinning, rest_skinning[:1], atol=1e-9) else np.eye(4)
    to_skeleton = below @ common
    placed = Gf.Matrix4d(*above.T.reshape(-1).tolist())
    names = [f"corrective_{k:03d}" for k in range(result.correctives.count)]

    def build(stage) -> None:
        set_clip_time(stage, len(result.frames), fps)
        stage.SetDefaultPrim(UsdSkel.Root.Define(stage, "/Result").GetPrim())
        skeleton = UsdSkel.Skeleton.Define(stage, "/Result/Skeleton")
        skeleton.AddTransformOp().Set(placed)
        joints = Vt.TokenArray(joint_paths(skinned.joint_names, parents))
        skeleton.CreateJointsAttr(joints)
        skeleton.CreateBindTransformsAttr(_matrices(to_skeleton @ np.linalg.inv(skinned.inverse_bind)))
        skeleton.CreateRestTransformsAttr(_matrices(_local_transforms(below @ rest_worlds, parents)))
        anim = UsdSkel.Animation.Define(stage, "/Result/Skeleton/Anim")
        anim.CreateJointsAttr(joints)
        anim.CreateBlendShapesAttr(Vt.TokenArray(names))
        t, q, s = _trs(_local_transforms(below @ worlds, parents))
        attrs = (anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr(),
                 anim.CreateBlendShapeWeightsAttr())
        for k in range(len(result.frames)):
            code = Usd.TimeCode(k)
            attrs[0].Set(Vt.Vec3fArray.FromNumpy(t[k].astype(np.float32)), code)
            attrs[1].Set(Vt.QuatfArray([Gf.Quatf(*map(float, x)) for x in q[k]]), code)
            attrs[2].Set(Vt.Vec3hArray.FromNumpy(s[k].astype(np.float16)), code)
            attrs[3].Set(Vt.FloatArray.FromNumpy(result.correctives.weights[k].astype(np.float32)), code)
        UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
        points = weld.unwelded(skinned.bind) @ to_skeleton[:3, :3].T + to_skeleton[:3, 3]
        mesh = define_mesh(stage, "/Result/Mesh", points, weld.file_faces, uvs)
        mesh.AddTransformOp().Set(placed)
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
        indices, values = influence_sets(skinned.weights.tocsr()[weld.of])
        binding.CreateJointIndicesPrimvar(False, indices.shape[1]).Set(Vt.IntArray.FromNumpy(indices.reshape(-1)))
        binding.CreateJointWeightsPrimvar(False, values.shape[1]).Set(Vt.FloatArray.FromNumpy(values.reshape(-1)))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        targets = []
        for name, (vertices, offsets) in zip(names, result.correctives.shapes):
            files = np.flatnonzero(np.isin(weld.of, vertices))      # every file copy of the welded vertices
            at = np.searchsorted(vertices, weld.of[files])
            shape = UsdSkel.BlendShape.Define(stage, f"/Result/Mesh/{name}")
            shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy((offsets[at] @ to_skeleton[:3, :3].T).astype(np.float32)))
            shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(files.astype(np.int32)))
            targets.append(shape.GetPath())
        binding.CreateBlendShapesAttr(Vt.TokenArray(names))
        binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    return written_stage(build)
