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

import igl
import numpy as np
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import make_studio as studio  # noqa: E402
from solver.io.meshes import write_bytes_atomic  # noqa: E402
from solver.io.skinning import read_skinned  # noqa: E402
from solver.mesh import vertex_adjacency  # noqa: E402
from solver.segmentation import load_segmentation, part_geometry  # noqa: E402

OUT_DIR = ROOT / "examples" / "studio" / "robot_of_shells"
GAP = 0.004  # m: how far apart neighbouring pieces stand (shell and shell, shell and ball)
CUT_STEP = 0.01  # m: how much farther from a joint its shells are cut back each round until they clear
CUT_ROUNDS = 12
WRIST_LEAD = 5  # frames over which the right wrist turns, before the arm's 10 (see robot_animation)
BALL_SUBDIVISIONS = 3  # an icosphere of 642 vertices


def skin_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The faces (m', 3) of the largest edge-connected component of (V, F): the skin, without eyes and teeth."""
    _, comp = connected_components(vertex_adjacency(F, len(V)), directed=False)
    return F[comp[F[:, 0]] == np.bincount(comp[F[:, 0]]).argmax()]


def closed_shell(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (k, 3) m, faces (f, 3), template vertex of each vertex (k,), -1 on a cut's centre) of the
    surface F (into V (n, 3)) closed over each of its boundary loops by a fan from the loop's centroid
    (solver.segmentation.part_geometry's closure), drawn in by GAP / 2 along the closed shell's normals, each
    fan given its own copies of its rim (a hard edge)."""
    seg = load_segmentation({"parts": ["shell"], "labels": [0] * len(V)}, len(V), F)
    geo = part_geometry(F, seg, V)
    closed, cap = geo.closed(0), geo.part_caps[0]
    used, local = np.unique(closed, return_inverse=True)
    local = local.reshape(-1, 3)
    X = geo.extended(V)[used]
    P = X - trimesh.Trimesh(X, local, process=False).vertex_normals * (GAP / 2)
    rim = np.unique(local[cap])
    rim = rim[used[rim] < len(V)]  # the cut's own vertices, not its centre
    copy = np.arange(len(used))
    copy[rim] = len(used) + np.arange(len(rim))
    faces = np.where(cap[:, None], copy[local], local)
    of = np.where(used < len(V), used, -1)
    return np.concatenate([P, P[rim]]), faces, np.concatenate([of, of[rim]])


def largest_patch(F: np.ndarray, n: int) -> np.ndarray:
    """The faces of F (over n vertices) in its largest edge-connected component."""
    _, comp = connected_components(vertex_adjacency(F, n), directed=False)
    return F[comp[F[:, 0]] == np.bincount(comp[F[:, 0]]).argmax()]


def seam_points(F: np.ndarray, labels: np.ndarray, p: int, q: int) -> np.ndarray:
    """The vertices of parts p and q that share an edge across their seam."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    across = ((labels[E[:, 0]] == p) & (labels[E[:, 1]] == q)) | ((labels[E[:, 0]] == q) & (labels[E[:, 1]] == p))
    return np.unique(E[across])


def part_shells(V: np.ndarray, F: np.ndarray, labels: np.ndarray, parents: np.ndarray,
                radius: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """closed_shell of every part of (V, F) (``labels`` (n,), ``parents`` (k,) -1 at the root), each cut back
    from its seam with its parent and with its children: its faces with a corner within ``radius`` (k,) m (the
    child's) of the seam dropped, so that it can turn about the joint there without meeting the shell across
    it (ball_joint fills the room between them)."""
    face_part = labels[F[:, 0]]
    near = [None if radius[p] == 0 else cKDTree(V[seam_points(F, labels, p, parents[p])])
            for p in range(len(parents))]
    shells = []
    for p in range(len(parents)):
        Fp = F[(face_part == p) & (labels[F] == p).all(1)]
        for j in [p, *np.flatnonzero(parents == p)]:
            if radius[j] > 0:
                Fp = Fp[~(near[j].query(V[Fp].reshape(-1, 3))[0] < radius[j]).reshape(-1, 3).any(1)]
        shells.append(closed_shell(V, largest_patch(Fp, len(V))))
    return shells


def ball_joint(centre: np.ndarray, size: float, shells: list) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a ball at a joint ``centre`` (3,) m, GAP from the nearest shell of ``shells``
    [(vertices, faces, ...)] and within ``size`` m (the body's there): what a turn about that joint moves
    within itself."""
    clearance = min(np.sqrt(igl.point_mesh_squared_distance(centre[None], P, f)[0][0]) for P, f, *_ in shells)
    ball = trimesh.creation.icosphere(BALL_SUBDIVISIONS, radius=min(clearance, size) - GAP)
    return np.asarray(ball.vertices) + centre, np.asarray(ball.faces)


def robot_pieces(V: np.ndarray, F: np.ndarray, labels: np.ndarray, parents: np.ndarray, bones: np.ndarray,
                 joints: np.ndarray, radius: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """[(vertices (k, 3) m, faces, template vertex of each vertex (-1: none), bone)] of the robot on the
    T-posed body (V, F): every part's shell (part_shells) on its bone (``bones`` (k,)), then a ball at every
    joint (``joints`` (k, 3) m, where each part turns) whose shells were cut back, on the part's bone."""
    shells = part_shells(V, F, labels, parents, radius)
    pieces = [(*s, int(bones[p])) for p, s in enumerate(shells)]
    for p in np.flatnonzero(radius > 0):
        size = np.linalg.norm(V[labels == p] - joints[p], axis=1).min()  # the ball stays inside the body
        P, f = ball_joint(joints[p], size, shells)
        pieces.append((P, f, np.full(len(P), -1), int(bones[p])))
    return pieces


def turning_joints(rig: studio.Rig, bones: np.ndarray, parents: np.ndarray, poses: list[dict]) -> np.ndarray:
    """(k,) the joint each part turns about: of the joints from its bone up to its parent part's bone, the
    one the animation turns most from the T-pose (a foot bound to its toes turns at the ankle)."""
    bind = studio.t_pose(rig)
    turn = np.zeros(len(rig.names))
    for pose in poses:
        for j, name in enumerate(rig.names):
            r = Rotation.from_rotvec(pose.get(name, np.zeros(3))) * Rotation.from_rotvec(bind.get(name, np.zeros(3))).inv()
            turn[j] = max(turn[j], r.magnitude())
    out = bones.copy()
    for p in np.flatnonzero(parents >= 0):
        chain, j = [], bones[p]
        while j >= 0 and j != bones[parents[p]]:
            chain.append(j)
            j = rig.parents[j]
        out[p] = max(chain, key=lambda j: turn[j])
    return out


def piece_frames(rig: studio.Rig, pieces: list, poses: list[dict], offsets: np.ndarray) -> np.ndarray:
    """(frames, k, 3) m: the T-posed pieces moved by the animation, each rigidly with its bone."""
    bind = rig.skinning(rig.world(studio.t_pose(rig)))
    out = []
    for pose, offset in zip(poses, offsets):
        S = rig.skinning(rig.world(pose, offset)) @ np.linalg.inv(bind)
        out.append(np.concatenate([P @ S[b, :3, :3].T + S[b, :3, 3] for P, _, _, b in pieces]))
    return np.array(out)


def colliding(frames: np.ndarray, pieces: list) -> set[tuple[int, int]]:
    """The pairs (a, b) of pieces where, in some frame of ``frames`` (f, k, 3), a vertex of a is inside b."""
    piece = np.concatenate([np.full(len(P), k) for k, (P, *_) in enumerate(pieces)])
    start = np.cumsum([0] + [len(P) for P, *_ in pieces])
    found = set()
    for V in frames:
        for b, (_, f, _, _) in enumerate(pieces):
            others = np.flatnonzero(piece != b)
            inside = others[np.abs(igl.fast_winding_number(V, f + start[b], V[others])) > 0.5]
            found |= {(int(a), b) for a in np.unique(piece[inside])}
    return found


def joint_radii(V, F, labels, parents, bones, joints, frames_of) -> np.ndarray:
    """(k,) m: how far every part's shells are cut back from the joint it hangs by: 0 where the animation
    (``frames_of(pieces)``) never brings the part's shell into its parent's, else grown by CUT_STEP from the
    joint's distance to the skin until neither enters the other in any frame."""
    radius = np.zeros(len(parents))
    for _ in range(CUT_ROUNDS):
        pieces = robot_pieces(V, F, labels, parents, bones, joints, radius)
        hit = colliding(frames_of(pieces), pieces)
        moving = {a if parents[a] == b else b for a, b in hit
                  if max(a, b) < len(parents) and (parents[a] == b or parents[b] == a)}
        print(f"cut radii {np.round(radius * 1000).astype(int).tolist()} mm: {len(hit)} colliding pairs "
              f"{sorted(hit)}")
        if not moving:
            if hit:
                raise RuntimeError(f"pieces that no joint joins collide: {sorted(hit)}")
            return radius
        for p in moving:
            radius[p] += CUT_STEP
    raise RuntimeError(f"the shells still collide after {CUT_ROUNDS} rounds: {sorted(hit)}")


def robot_animation(rig: studio.Rig, V: np.ndarray, labels: np.ndarray, parts: list[str]) -> tuple:
    """make_studio.animation's HandOnHip (poses, root offsets (F, 3) m) with the right wrist turned over the
    first WRIST_LEAD frames instead of the arm's 10: turned with the arm, the rigid hand's edge passes 10 mm
    through the hip and thigh shells on its way (frames 7-8), where a skin's hand only grazes its hip."""
    poses, offsets = studio.animation(rig, V, labels, parts)
    wrist = poses[-1]["RightHand"]
    return [{**pose, "RightHand": studio.smooth(k / WRIST_LEAD) * wrist} for k, pose in enumerate(poses)], offsets


def shell_uvs(pieces: list) -> np.ndarray:
    """(k, 2) UVs of all pieces in order: each piece's front view, one island per piece, packed in a grid."""
    cols = int(np.ceil(np.sqrt(len(pieces))))
    out = []
    for k, (P, *_) in enumerate(pieces):
        lo, span = P[:, :2].min(0), np.ptp(P[:, :2], axis=0).max()
        out.append(((P[:, :2] - lo) / span * 0.9 + 0.05 + [k % cols, k // cols]) / cols)
    return np.concatenate(out)


def robot_mesh(pieces: list) -> tuple:
    """The robot as make_studio.character_glb's body (V_T (k, 3) m, faces, joints (k, 4), weights (k, 4), uv):
    each piece bound whole to its bone."""
    V = np.concatenate([P for P, *_ in pieces])
    start = np.cumsum([0] + [len(P) for P, *_ in pieces])
    J = np.zeros((len(V), 4), np.int64)
    J[:, 0] = np.concatenate([np.full(len(P), b) for P, _, _, b in pieces])
    w = np.zeros((len(V), 4))
    w[:, 0] = 1
    return V, np.concatenate([f + s for (_, f, *_), s in zip(pieces, start)]), J, w, shell_uvs(pieces)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    anny = read_skinned((studio.SKINNED / "character.glb").read_bytes(), "character.glb")
    studio.FACES = anny.faces
    seg = json.loads((studio.SKINNED / "segmentation.json").read_text())
    labels, parts = np.asarray(seg["labels"]), seg["parts"]
    parents = np.array([parts.index(seg["parents"][p]) if p in seg["parents"] else -1 for p in parts])
    rig = studio.Rig(anny, -anny.inverse_bind[:, :3, 3])
    bind = rig.world(studio.t_pose(rig))
    V = rig.skin(anny.rest, bind)  # the body in the T-pose the robot is cut and bound in
    F = skin_faces(V, anny.faces)
    bones = np.array([int(np.argmax(rig.dense()[labels == p].sum(0))) for p in range(len(parts))])
    poses, offsets = robot_animation(rig, anny.rest, labels, parts)
    joints = bind[turning_joints(rig, bones, parents, poses), :3, 3]
    radius = joint_radii(V, F, labels, parents, bones, joints,
                         lambda pieces: piece_frames(rig, pieces, poses, offsets))
    pieces = robot_pieces(V, F, labels, parents, bones, joints, radius)
    robot = robot_mesh(pieces)
    args.out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(args.out / "robot.glb", studio.character_glb(rig, robot, None, [(poses, offsets, "HandOnHip")],
                                                                   names=("Robot", "Plastic")))
    balls = [parts[p] for p in np.flatnonzero(radius > 0)]
    info = {"name": args.out.name,
            "description": "a robot of shells: anny's thin body, T-posed, cut along its 17 parts, each closed over "
                           f"its cuts and drawn in so that neighbours stand {GAP * 1000:.0f} mm apart; at every "
                           "joint its animation turns, both shells cut back until they clear each other in every "
                           "frame and a ball joint between them; each piece bound whole to its Mixamo bone (no "
                           "skin, no blend), centimetres under a 0.01 Armature, split along its cuts; its right "
                           "hand goes onto its right hip while its knees bend.",
            "fps": studio.FPS, "frames": studio.FRAMES, "up": "y", "ground": "auto",
            "files": {"robot.glb": "skinned, animated robot (clip HandOnHip): a source, or a target in its bind pose"},
            "shells": parts, "ball_joints": balls, "cut_back_mm": {parts[p]: round(float(radius[p]) * 1000)
                                                                     for p in np.flatnonzero(radius > 0)},
            "gap_mm": GAP * 1000, "vertices": int(len(robot[0])), "joints": len(rig.names)}
    (args.out / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"{args.out}: {len(parts)} shells, {len(balls)} ball joints, {len(robot[0])} vertices, "
          f"{(args.out / 'robot.glb').stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
