"""Generate the bundled robot of shells under ``examples/studio/robot_of_shells/``: a character with no skin at
all, every body part a separate closed shell bound rigidly to its bone, as a robot or a segmented mannequin is
downloaded.

Usage (no extra needed: it starts from the anny body and skin that tools/make_skinned.py wrote, and reuses
tools/make_studio.py's Mixamo rig, T-pose, animation and GLB writer)::

    python tools/make_robot.py              # examples/studio/robot_of_shells/robot.glb, case.json
    python tools/make_robot.py --out DIR

The robot is anny's thin body cut along its 17 parts (examples/skinned/.../segmentation.json; eyes and teeth
left out), each part's cut closed by a fan from its centroid (solver.segmentation.part_geometry's closure), then
drawn in by ``GAP / 2`` along its normals: neighbouring shells stand about ``GAP`` apart at every joint, touching
nowhere. Each shell is bound whole to the Mixamo joint that carries most of the skin it was cut from, and split
along its cut (a hard edge, as exporters split normals), one UV island per shell. Bound in the T-pose, in
centimetres under a 0.01 Armature, it holds studio's ``HandOnHip`` (24 keyframes at 24 fps): the right hand onto
the right hip while the knees bend, every shell moving rigidly with its bone.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import make_studio as studio  # noqa: E402
from solver.io.meshes import write_bytes_atomic  # noqa: E402
from solver.io.skinning import read_skinned  # noqa: E402
from solver.mesh import vertex_adjacency  # noqa: E402
from solver.segmentation import load_segmentation, part_geometry  # noqa: E402

OUT_DIR = ROOT / "examples" / "studio" / "robot_of_shells"
GAP = 0.004  # m: how far apart neighbouring shells stand at a joint


def skin_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The faces (m', 3) of the largest edge-connected component of (V, F): the skin, without eyes and teeth."""
    _, comp = connected_components(vertex_adjacency(F, len(V)), directed=False)
    return F[comp[F[:, 0]] == np.bincount(comp[F[:, 0]]).argmax()]


def part_shells(V: np.ndarray, F: np.ndarray, seg: dict) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """[(vertices (k, 3) m, faces (f, 3), template vertex of each vertex (k,), -1 on a cut's centre)] of every
    part of ``seg`` on (V, F): its faces closed over its cuts, drawn in by GAP / 2 along the closed shell's
    normals, the cut's fan given its own copies of the rim (a hard edge)."""
    segmentation = load_segmentation(seg, len(V), F)
    geo = part_geometry(F, segmentation, V)
    X = geo.extended(V)
    shells = []
    for p in range(segmentation.n_parts):
        closed, cap = geo.closed(p), geo.part_caps[p]
        used, local = np.unique(closed, return_inverse=True)
        local = local.reshape(-1, 3)
        mesh = trimesh.Trimesh(X[used], local, process=False)
        P = X[used] - mesh.vertex_normals * (GAP / 2)
        rim = np.unique(local[cap])
        rim = rim[used[rim] < len(V)]  # the cut's own vertices, not its centre
        copy = np.arange(len(used))
        copy[rim] = len(used) + np.arange(len(rim))
        faces = np.where(cap[:, None], copy[local], local)
        of = np.where(used < len(V), used, -1)
        shells.append((np.concatenate([P, P[rim]]), faces, np.concatenate([of, of[rim]])))
    return shells


def shell_uvs(shells: list) -> np.ndarray:
    """(k, 2) UVs of all shells in order: each shell's front view, one island per shell, packed in a grid."""
    cols = int(np.ceil(np.sqrt(len(shells))))
    out = []
    for k, (P, _, _) in enumerate(shells):
        lo, span = P[:, :2].min(0), np.ptp(P[:, :2], axis=0).max()
        out.append(((P[:, :2] - lo) / span * 0.9 + 0.05 + [k % cols, k // cols]) / cols)
    return np.concatenate(out)


def robot_mesh(rig: studio.Rig, shells: list) -> tuple:
    """The robot as make_studio.character_glb's body (V_T (k, 3) m, faces, joints (k, 4), weights (k, 4), uv):
    each shell bound whole to the joint carrying most of its template vertices' weight, turned into the T-pose."""
    W = rig.dense()
    V, faces, joints, offset = [], [], [], 0
    for P, f, of in shells:
        bone = int(np.argmax(W[of[of >= 0]].sum(0)))
        V.append(P), faces.append(f + offset), joints.append(np.full(len(P), bone))
        offset += len(P)
    V, joints = np.concatenate(V), np.concatenate(joints)
    J = np.zeros((len(V), 4), np.int64)
    J[:, 0] = joints
    w = np.zeros((len(V), 4))
    w[:, 0] = 1
    return rig.skin(V, rig.world(studio.t_pose(rig)), J, w), np.concatenate(faces), J, w, shell_uvs(shells)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    anny = read_skinned((studio.SKINNED / "character.glb").read_bytes(), "character.glb")
    studio.FACES = anny.faces
    seg = json.loads((studio.SKINNED / "segmentation.json").read_text())
    labels, parts = np.asarray(seg["labels"]), seg["parts"]
    rig = studio.Rig(anny, -anny.inverse_bind[:, :3, 3])
    shells = part_shells(anny.rest, skin_faces(anny.rest, anny.faces), seg)
    poses, offsets = studio.animation(rig, anny.rest, labels, parts)
    robot = robot_mesh(rig, shells)
    args.out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(args.out / "robot.glb", studio.character_glb(rig, robot, None, [(poses, offsets, "HandOnHip")],
                                                                   names=("Robot", "Plastic")))
    info = {"name": args.out.name,
            "description": "a robot of shells: anny's thin body cut along its 17 parts, each closed over its cuts "
                           f"and drawn in so that neighbours stand {GAP * 1000:.0f} mm apart, bound whole to its "
                           "Mixamo bone (no skin, no blend), T-posed, centimetres under a 0.01 Armature, split "
                           "along its cuts; its right hand goes onto its right hip while its knees bend.",
            "fps": studio.FPS, "frames": studio.FRAMES, "up": "y", "ground": "auto",
            "files": {"robot.glb": "skinned, animated robot (clip HandOnHip): a source, or a target in its bind pose"},
            "shells": parts, "gap_mm": GAP * 1000, "vertices": int(len(robot[0])), "joints": len(rig.names)}
    (args.out / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"{args.out}: {len(shells)} shells, {len(robot[0])} vertices, "
          f"{(args.out / 'robot.glb').stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
