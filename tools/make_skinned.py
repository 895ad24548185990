"""Generate the bundled skinned, animated source under ``examples/skinned/`` from the ``anny`` body model.

Usage (needs the ``fixtures`` extra, as tools/make_examples.py, whose bodies, rig,
skinning and segmentation this script imports, and tools/make_sequences.py, whose walk)::

    python tools/make_skinned.py              # examples/skinned/walk_thin_to_big/
    python tools/make_skinned.py --out DIR

``walk_thin_to_big/`` holds
  character.glb      the thin body (make_examples.THIN_M) rigged and skinned as anny is: one joint node per
                     anny bone (104), each at its rest head with no rest rotation (translation = head - parent
                     head), inverse bind matrices translate(-head), anny's linear blend skinning weights (up to 9
                     per vertex: JOINTS_0..2 / WEIGHTS_0..2), and one animation "walk": make_sequences' walk
                     cycle (36 keyframes at 30 fps, LINEAR), a rotation channel per moving bone (its rotation
                     vector as a quaternion: a bone's rest frame is the world's, so a glTF local rotation is
                     make_examples' "local-ref" rotation) and a translation channel on the root (the planted
                     feet's root motion). The mesh is the bind pose (anny's rest A-pose, soles on y = 0).
  target_rest.glb    the big body (make_examples.BIG_F) at rest, the same template.
  target_skinned.glb the big body rigged and skinned as character.glb is (its own bone heads), one still key
                     ("rest"): a skinned target, whose result comes back on its own skeleton (docs/sequences.md,
                     "The result on your rig").
  segmentation.json  the bundled 17-part segmentation (make_examples.segment).
  joint_parts.json   {anny bone: part} (make_examples.bone_part): the joint -> part map that gives the bundled
                     parts from the skin weights (solver.io.skin_segmentation.weight_segmentation).
  reference.npz      anny's own forward pass (pose_parameterization="world", given the same bone transforms)
                     at keyframes ``frames``: ``vertices`` float32 (k, n, 3), ``frames`` int, ``times`` s; what
                     tests/sequence/test_skinning.py holds the GLB's skinning to.
  case.json          name, description, fps, frames, up, ground, bodies, files.
Metres, Y up, the character facing +Z.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import make_examples as mx  # noqa: E402  (imported, not edited)
import make_sequences as ms  # noqa: E402
from solver.io.glb_buffer import GlbBuffer  # noqa: E402
from solver.io.meshes import mesh_bytes, write_bytes_atomic  # noqa: E402

OUT_DIR = ROOT / "examples" / "skinned"
NAME = "walk_thin_to_big"
REFERENCE_FRAMES = (0, 9, 18, 27)


def anny_posed(model, body: mx.Body, pose: dict, offset: np.ndarray) -> np.ndarray:
    """(n, 3) vertices of anny's own forward pass given make_examples.bone_transforms of ``pose`` as world bone
    poses, in our frame, translated by the root ``offset`` (as make_examples.check_against_anny)."""
    with torch.no_grad():
        transforms = mx.bone_transforms(model, body, {k: torch.as_tensor(v, dtype=mx.DTYPE) for k, v in pose.items()})
        c, o = mx.ZUP_TO_YUP, body.offset
        rot = c.T @ transforms[:, :, :3] @ c
        trans = (c.T @ (transforms[:, :, :3] @ o + transforms[:, :, 3] - o)[:, :, None])[:, :, 0]
        rest_poses = model(phenotype_kwargs=body.params)["rest_bone_poses"][0].to(mx.DTYPE)
        t_h = torch.eye(4, dtype=mx.DTYPE).repeat(len(rot), 1, 1)
        t_h[:, :3, :3], t_h[:, :3, 3] = rot, trans
        theirs = model(pose_parameters=(t_h @ rest_poses)[None], phenotype_kwargs=body.params,
                       pose_parameterization="world")["vertices"][0].to(mx.DTYPE)
        return (theirs @ c.T + o).numpy() + offset


def skinned_glb(model, body: mx.Body, faces: np.ndarray, poses: list[dict], offsets: np.ndarray, fps: float,
                clip: str = "walk") -> bytes:
    """The GLB of ``body`` rigged with anny's bones and weights, animated by ``poses`` and root ``offsets`` (the
    animation named ``clip``)."""
    import pygltflib as g
    heads = body.heads.numpy()
    parents = list(model.bone_parents)
    names = list(model.bone_labels)
    J = len(names)
    buf = GlbBuffer()

    # skin weights: anny's (n, 9) influences padded to three sets of four
    idx = model.vertex_bone_indices.long().numpy()
    w = model.vertex_bone_weights.double().numpy()
    order = np.argsort(-w, axis=1)
    idx, w = np.take_along_axis(idx, order, 1), np.take_along_axis(w, order, 1)
    sets = -(-idx.shape[1] // 4)
    pad = sets * 4 - idx.shape[1]
    idx = np.pad(idx, ((0, 0), (0, pad)))
    w = np.pad(w, ((0, 0), (0, pad)))
    idx[w == 0] = 0  # glTF: unused slots are joint 0 with weight 0
    w = (w / w.sum(1, keepdims=True)).astype(np.float32)
    attributes = g.Attributes(POSITION=buf.add(body.rest.numpy().astype(np.float32), g.VEC3, g.FLOAT, g.ARRAY_BUFFER,
                                           minmax=True))
    for k in range(sets):
        setattr(attributes, f"JOINTS_{k}", buf.add(idx[:, 4 * k:4 * k + 4].astype(np.uint8), g.VEC4, g.UNSIGNED_BYTE,
                                               g.ARRAY_BUFFER))
        setattr(attributes, f"WEIGHTS_{k}", buf.add(w[:, 4 * k:4 * k + 4], g.VEC4, g.FLOAT, g.ARRAY_BUFFER))
    indices = buf.add(faces.astype(np.uint32).reshape(-1), g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER)
    ibm = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    ibm[:, :3, 3] = -heads
    inverse_bind = buf.add(ibm.transpose(0, 2, 1).reshape(J, 16), g.MAT4, g.FLOAT)  # column-major

    nodes = []
    for b in range(J):
        p = parents[b]
        t = heads[b] - (heads[p] if p >= 0 else 0.0)
        nodes.append(g.Node(name=names[b], translation=[float(x) for x in t],
                            children=[c for c in range(J) if parents[c] == b] or None))
    nodes.append(g.Node(name="body", mesh=0, skin=0))

    times = buf.add((np.arange(len(poses)) / fps).astype(np.float32), g.SCALAR, g.FLOAT, minmax=True)
    samplers, channels = [], []
    moving = sorted({b for pose in poses for b in pose}, key=names.index)
    for bone in moving:
        rotvecs = np.array([pose.get(bone, [0.0, 0.0, 0.0]) for pose in poses], float)
        quats = Rotation.from_rotvec(np.deg2rad(rotvecs)).as_quat().astype(np.float32)  # x, y, z, w
        samplers.append(g.AnimationSampler(input=times, output=buf.add(quats, g.VEC4, g.FLOAT), interpolation="LINEAR"))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                           target=g.AnimationChannelTarget(node=names.index(bone), path="rotation")))
    root = parents.index(-1)
    root_t = (heads[root] + offsets).astype(np.float32)
    samplers.append(g.AnimationSampler(input=times, output=buf.add(root_t, g.VEC3, g.FLOAT), interpolation="LINEAR"))
    channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                       target=g.AnimationChannelTarget(node=root, path="translation")))

    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="shape-transfer tools/make_skinned.py"), scene=0,
                   scenes=[g.Scene(nodes=[root, J])], nodes=nodes,
                   meshes=[g.Mesh(name="body", primitives=[g.Primitive(attributes=attributes, indices=indices,
                                                                      mode=g.TRIANGLES)])],
                   skins=[g.Skin(joints=list(range(J)), inverseBindMatrices=inverse_bind, skeleton=root)],
                   animations=[g.Animation(name=clip, samplers=samplers, channels=channels)])
    buf.attach(gltf)
    return b"".join(gltf.save_to_bytes())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    model = mx.load_model()
    faces = model.faces.numpy().astype(np.int64)
    template = mx.make_body(model, {})
    seg = mx.segment(model, template.rest.numpy(), faces)
    ctx = mx.Context(model, faces, np.asarray(seg["labels"]))
    src, tgt = mx.make_body(model, mx.THIN_M), mx.make_body(model, mx.BIG_F)
    poses, stance = ms.walk_poses(ms.FRAMES, ms.FPS)
    frames = ms.planted(ctx, src, poses, stance)
    offsets = np.stack([(frames[k] - ms.posed(ctx, src, p)).mean(0) for k, p in enumerate(poses)])
    folder = args.out / NAME
    folder.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(folder / "character.glb", skinned_glb(model, src, faces, poses, offsets, ms.FPS))
    write_bytes_atomic(folder / "target_rest.glb", mesh_bytes(tgt.rest.numpy(), faces, "glb"))
    write_bytes_atomic(folder / "target_skinned.glb", skinned_glb(model, tgt, faces, [{}], np.zeros((1, 3)), ms.FPS,
                                                                  clip="rest"))
    reference = np.stack([anny_posed(model, src, poses[k], offsets[k]) for k in REFERENCE_FRAMES])
    ours = frames[list(REFERENCE_FRAMES)]
    np.savez_compressed(folder / "reference.npz", vertices=reference.astype(np.float32),
                        frames=np.array(REFERENCE_FRAMES), times=np.array(REFERENCE_FRAMES) / ms.FPS)
    (folder / "segmentation.json").write_text(json.dumps(seg))
    (folder / "joint_parts.json").write_text(json.dumps({b: mx.bone_part(b) for b in model.bone_labels}, indent=0))
    info = {"name": NAME, "description": "anny's thin body rigged and skinned with anny's own bones and weights, "
                                         "walking (make_sequences' walk cycle, 36 keyframes at 30 fps); target: "
                                         "the big body at rest.",
            "fps": ms.FPS, "frames": len(poses), "up": "y", "ground": "auto",
            "source": mx.body_info(src), "target": mx.body_info(tgt),
            "anny_vs_make_examples_skinning_max_m": float(np.abs(reference - ours).max()),
            "files": {"character.glb": "skinned, animated source (bind pose = source_rest)",
                      "target_rest.glb": "target at rest", "target_skinned.glb": "target at rest, rigged and skinned",
                      "segmentation.json": "bundled 17 parts",
                      "joint_parts.json": "anny bone -> part", "reference.npz": "anny's own posed vertices"}}
    (folder / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    sizes = {p.name: round(p.stat().st_size / 1e6, 2) for p in folder.iterdir()}
    print(f"{folder}: {len(poses)} frames, MB {sizes}, anny vs ours max {info['anny_vs_make_examples_skinning_max_m']:.2e} m")


if __name__ == "__main__":
    main()
