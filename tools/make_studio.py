"""Generate the bundled studio-like characters under ``examples/studio/``: anny's bodies as a downloaded character
comes, not as the solver was built for.

Usage (no extra needed: it starts from the anny bodies and skin that tools/make_skinned.py wrote)::

    python tools/make_studio.py              # examples/studio/hand_on_hip_knee_bend/, soldier_walk/
    python tools/make_studio.py --out DIR

Each character (the thin body, and the big body as the second one) is written as a Mixamo download is:
  - a Mixamo-style skeleton (``mixamorig:Hips`` ... ``mixamorig:RightHandPinky3``, 52 joints), anny's 104 bones
    grouped onto it and its weights summed, the four largest kept per vertex;
  - bound in a T-pose (the arms raised to the horizontal from anny's A-pose by linear blend skinning, the
    joints' bind matrices rotated with them);
  - in centimetres under an ``Armature`` node scaled 0.01, Y up;
  - two meshes bound to the one skin: ``Body``, its vertices split along UV seams (one UV island per body part:
    13,718 vertices become some 14,500), and ``Armor``: a chest plate, a belt, two bracers and two shin guards,
    shells 4 mm thick standing 6 mm off the skin, each bound rigidly to the bone that carries it, split along
    their rims (hard edges) as exporters split normals;
  - two materials.
The thin character holds one animation, ``HandOnHip`` (24 keyframes at 24 fps): from its A-pose its right hand
goes onto its right hip (frame 10) and stays, while both knees bend (frames 6-23) with the feet kept on the
ground. The big character holds the same skeleton at its own joints (anny's joint heads moved with the skin they
carry) and two animations, as an engine's take list: ``Idle``, two identical keys of its bind pose (what a
character-only download holds), then its own ``HandOnHip``.

``hand_on_hip_knee_bend/`` holds character.glb (the source), target.glb (the target) and case.json.
``soldier_walk/`` holds the two in lamellar armour (every shell cut into 6 plates, 36 pieces, each on its own
bone): soldier.glb walking (anny's bundled walk cycle on the Mixamo rig, 36 keyframes at 30 fps) and
soldier_big.glb still.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import trimesh
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.io.glb_buffer import GlbBuffer  # noqa: E402
from solver.io.meshes import read_mesh, write_bytes_atomic  # noqa: E402
from solver.io.gltf_scene import local_trs  # noqa: E402
from solver.io.skinning import animated_trs, animation_times, read_skinned  # noqa: E402
from solver.segmentation import face_labels  # noqa: E402

SKINNED = ROOT / "examples" / "skinned" / "walk_thin_to_big"
OUT_DIR = ROOT / "examples" / "studio"
NAME = "hand_on_hip_knee_bend"
FRAMES, FPS = 24, 24.0
SOLDIER, PLATES, PLATE_INSET = "soldier_walk", 6, 0.04  # each shell cut into 6 plates, each 4 % smaller
CM = 100.0  # the file's units per metre

SIDES = {"L": "Left", "R": "Right"}
FINGERS = {"1": "Thumb", "2": "Index", "3": "Middle", "4": "Ring", "5": "Pinky"}


def mixamo_joint(anny: str) -> str:
    """The Mixamo joint an anny bone is grouped into."""
    base, _, side = anny.partition(".")
    s = SIDES.get(side, "")
    if base in ("root", "pelvis", "spine05"):
        return "Hips"
    if base in ("spine04", "spine03"):
        return "Spine"
    if base == "spine02":
        return "Spine1"
    if base == "spine01":
        return "Spine2"
    if base.startswith("neck"):
        return "Neck"
    if base in ("head", "eye"):
        return "Head"
    if base in ("clavicle", "shoulder01"):
        return f"{s}Shoulder"
    if base.startswith("upperarm"):
        return f"{s}Arm"
    if base.startswith("lowerarm"):
        return f"{s}ForeArm"
    if base in ("wrist",) or base.startswith("metacarpal"):
        return f"{s}Hand"
    if base.startswith("finger"):
        finger, k = base[len("finger"):].split("-")
        return f"{s}Hand{FINGERS[finger]}{k}"
    if base.startswith("upperleg"):
        return f"{s}UpLeg"
    if base.startswith("lowerleg"):
        return f"{s}Leg"
    if base == "foot":
        return f"{s}Foot"
    if base.startswith("toe"):
        return f"{s}ToeBase"
    raise KeyError(anny)


class Rig:
    """A Mixamo-style skeleton over anny's skin: joints, their heads in the A-pose (metres), parents, weights."""

    def __init__(self, anny, heads_anny: np.ndarray):
        group = [mixamo_joint(n) for n in anny.joint_names]
        self.names = list(dict.fromkeys(group))
        index = {n: k for k, n in enumerate(self.names)}
        first = [group.index(n) for n in self.names]  # each joint at the head of its first anny bone
        self.heads = heads_anny[first]
        self.parents = np.array([index[group[anny.joint_parents[b]]] if anny.joint_parents[b] >= 0 else -1
                                 for b in first])
        G = np.zeros((len(anny.joint_names), len(self.names)))
        G[np.arange(len(group)), [index[g] for g in group]] = 1
        W = anny.weights @ G
        top = np.argsort(-W, axis=1)[:, :4]  # Mixamo's four influences per vertex
        w = np.take_along_axis(W, top, 1)
        self.joints, self.weights = top, w / w.sum(1, keepdims=True)

    def dense(self) -> np.ndarray:
        W = np.zeros((len(self.joints), len(self.names)))
        np.put_along_axis(W, self.joints, self.weights, 1)
        return W

    def world(self, pose: dict, offset=np.zeros(3)) -> np.ndarray:
        """(J, 4, 4) joint world matrices of ``pose`` {joint: rotation vector (rad), local to the A-pose's
        world-aligned frames}, the root moved by ``offset`` (m)."""
        G = np.zeros((len(self.names), 4, 4))
        for j in range(len(self.names)):  # parents come first
            local = np.eye(4)
            local[:3, :3] = Rotation.from_rotvec(pose.get(self.names[j], np.zeros(3))).as_matrix()
            p = self.parents[j]
            local[:3, 3] = self.heads[j] - (self.heads[p] if p >= 0 else -offset)
            G[j] = local if p < 0 else G[p] @ local
        return G

    def skinning(self, G: np.ndarray) -> np.ndarray:
        """(J, 4, 4) skinning matrices of world matrices ``G`` from the A-pose (frames world-aligned)."""
        S = G.copy()
        S[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], self.heads)
        return S

    def skin(self, V: np.ndarray, G: np.ndarray, joints=None, weights=None) -> np.ndarray:
        joints = self.joints if joints is None else joints
        weights = self.weights if weights is None else weights
        S = self.skinning(G)
        M = np.einsum("nk,nkab->nab", weights, S[joints])
        return np.einsum("nab,nb->na", M[:, :3, :3], V) + M[:, :3, 3]


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vector turning direction ``a`` onto ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    return axis / s * np.arctan2(s, a @ b) if s > 1e-12 else np.zeros(3)


def t_pose(rig: Rig) -> dict:
    """The pose that raises both arms to the horizontal, forearms in line."""
    pose = {}
    for side in ("Left", "Right"):
        j = {n: rig.names.index(f"{side}{n}") for n in ("Arm", "ForeArm", "Hand")}
        out = np.array([np.sign(rig.heads[j["Arm"], 0]), 0.0, 0.0])
        upper = rig.heads[j["ForeArm"]] - rig.heads[j["Arm"]]
        pose[f"{side}Arm"] = align(upper, out)
        R = Rotation.from_rotvec(pose[f"{side}Arm"])
        fore = R.apply(rig.heads[j["Hand"]] - rig.heads[j["ForeArm"]])
        pose[f"{side}ForeArm"] = (R.inv() * Rotation.from_rotvec(align(fore, out)) * R).as_rotvec()
    return pose


def hand_on_hip(rig: Rig, V: np.ndarray, labels: np.ndarray, parts: list[str]) -> dict:
    """Right shoulder, elbow and wrist turns that lay the right palm on the right hip, akimbo: the wrist placed
    beside the iliac crest by two-bone inverse kinematics (the elbow out and back), then the wrist turned so
    that the palm lies on the skin without entering it."""
    out = np.sign(rig.heads[rig.names.index("RightArm"), 0])  # the right side's x direction
    j = {n: rig.names.index(f"Right{n}") for n in ("Arm", "ForeArm", "Hand")}
    S, E0, H0 = rig.heads[j["Arm"]], rig.heads[j["ForeArm"]], rig.heads[j["Hand"]]
    a, b = np.linalg.norm(E0 - S), np.linalg.norm(H0 - E0)
    torso = np.flatnonzero(np.isin(labels, [parts.index("hips"), parts.index("belly")]))
    crest = V[torso][np.abs(V[torso][:, 1] - np.percentile(V[labels == parts.index("hips"), 1], 90)) < 0.01]
    side = crest[np.argmax(out * crest[:, 0])]
    wrist = side + [0.035 * out, 0.03, -0.02]  # beside and a little above and behind the crest
    d = np.linalg.norm(wrist - S)
    u = (wrist - S) / d
    pole = np.array([out, 0.0, -0.6])  # the elbow goes out and back
    pole -= (pole @ u) * u
    pole /= np.linalg.norm(pole)
    cos = np.clip((a * a + d * d - b * b) / (2 * a * d), -1, 1)
    elbow = S + a * (cos * u + np.sqrt(1 - cos * cos) * pole)
    pose = {"RightArm": align(E0 - S, elbow - S)}
    R = Rotation.from_rotvec(pose["RightArm"])
    pose["RightForeArm"] = (R.inv() * Rotation.from_rotvec(align(R.apply(H0 - E0), wrist - elbow)) * R).as_rotvec()

    hand = np.flatnonzero(labels == parts.index("hand_r"))
    normals = trimesh.Trimesh(V, FACES, process=False).vertex_normals
    tree = cKDTree(V[torso])

    def cost(x):
        P = rig.skin(V[hand], rig.world({**pose, "RightHand": x}), rig.joints[hand], rig.weights[hand])
        d, i = tree.query(P)
        depth = np.minimum(0, np.einsum("ij,ij->i", P - V[torso][i], normals[torso][i]))
        return (np.sort(d)[:40].mean() - 0.002) ** 2 * 100 + 50 * (depth ** 2).sum() + 1e-4 * (x ** 2).sum()
    best = minimize(cost, np.zeros(3), method="Powell", options={"maxiter": 5000, "xtol": 1e-4, "ftol": 1e-12})
    return {**pose, "RightHand": best.x}


def smooth(t: float) -> float:
    t = min(max(t, 0.0), 1.0)
    return t * t * (3 - 2 * t)


def animation(rig: Rig, V: np.ndarray, labels: np.ndarray, parts: list[str]) -> tuple[list[dict], np.ndarray]:
    """The keyframes of HandOnHip: (poses, root offsets (F, 3) m), the feet kept on the ground."""
    hip = hand_on_hip(rig, V, labels, parts)
    feet = np.flatnonzero(np.isin(labels, [parts.index("foot_l"), parts.index("foot_r")]))
    floor = V[feet, 1].min()
    poses, offsets = [], []
    for k in range(FRAMES):
        a, b = smooth(k / 10), smooth((k - 6) / 17)
        pose = {j: a * r for j, r in hip.items()}
        for side in ("Left", "Right"):
            pose[f"{side}UpLeg"] = np.deg2rad([-28.0 * b, 0, 0])
            pose[f"{side}Leg"] = np.deg2rad([56.0 * b, 0, 0])
            pose[f"{side}Foot"] = np.deg2rad([-28.0 * b, 0, 0])
        lowered = rig.skin(V[feet], rig.world(pose), rig.joints[feet], rig.weights[feet])
        poses.append(pose)
        offsets.append(np.array([0.0, floor - lowered[:, 1].min(), 0.0]))
    return poses, np.array(offsets)


def anny_walk(anny, rig: Rig) -> tuple[list[dict], np.ndarray, float]:
    """(poses, root offsets (F, 3) m, fps) of the bundled anny walk (examples/skinned, tools/make_sequences'
    cycle) on the Mixamo rig: each joint turned by its anny bones' local turns in a row (a bone's rest frame is
    the world's in both rigs), the root moved as anny's."""
    times = animation_times(anny, None, 0)
    trs = animated_trs(anny, times, 0)
    group = [mixamo_joint(n) for n in anny.joint_names]
    poses = [dict() for _ in times]
    for name in rig.names:
        chain = [group.index(name)]
        while True:  # down the group while it is a chain (a twist bone after its limb's, not a side branch)
            kids = [b for b in np.flatnonzero(anny.joint_parents == chain[-1]) if group[b] == name]
            if len(kids) != 1:
                break
            chain.append(int(kids[0]))
        turn = Rotation.from_quat(trs[int(anny.joint_nodes[chain[0]])][1])
        for b in chain[1:]:
            turn = turn * Rotation.from_quat(trs[int(anny.joint_nodes[b])][1])
        for k, r in enumerate(turn.as_rotvec().reshape(-1, 3)):
            poses[k][name] = r
    root = int(anny.joint_nodes[np.flatnonzero(anny.joint_parents < 0)[0]])
    offsets = trs[root][0] - local_trs(anny.doc.gltf.nodes[root])[0]
    return poses, offsets, float(round(1.0 / np.median(np.diff(times)), 3))


# -- armour ---------------------------------------------------------------------------------

def patch_selections(V: np.ndarray, labels: np.ndarray, parts: list[str]) -> dict[str, np.ndarray]:
    """{piece: template vertices of the skin it covers}, chosen on the source's body and used on both."""
    normals = trimesh.Trimesh(V, FACES, process=False).vertex_normals
    part = {p: labels == parts.index(p) for p in parts}
    chest_y = V[part["chest"], 1]
    select = {"chest_plate": part["chest"] & (normals[:, 2] > 0.55) & (np.abs(V[:, 0]) < 0.11)
              & (V[:, 1] < np.percentile(chest_y, 80))}
    torso = part["hips"] | part["belly"]
    waist = (V[part["hips"], 1].max() + V[part["belly"], 1].min()) / 2  # where the two parts meet
    select["belt"] = torso & (np.abs(V[:, 1] - waist) < 0.05)
    for s in ("l", "r"):
        fore = part[f"forearm_{s}"]
        along = V[fore, 1]
        select[f"bracer_{s}"] = fore & (V[:, 1] > np.percentile(along, 25)) & (V[:, 1] < np.percentile(along, 70))
        shin = part[f"shin_{s}"]
        lo, hi = np.percentile(V[shin, 1], [20, 85])
        select[f"shin_guard_{s}"] = shin & (normals[:, 2] > 0.35) & (V[:, 1] > lo) & (V[:, 1] < hi)
    return {k: np.flatnonzero(v) for k, v in select.items()}


def patch_faces(selected: np.ndarray) -> np.ndarray:
    """The template faces whose corners are all ``selected``, their largest edge-connected patch."""
    inside = np.isin(FACES, selected).all(1)
    mesh = trimesh.Trimesh(np.zeros((FACES.max() + 1, 3)), FACES[inside], process=False)
    groups = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))
    return FACES[inside][max(groups, key=len)]


def shell(V: np.ndarray, patch: np.ndarray, offset=0.006, thickness=0.004, inset=0.0):
    """(vertices, faces) of a closed shell over the skin patch ``patch`` (faces into V): its outer and inner
    sides along the skin's normals, and a rim of its own vertices (a hard edge: split as exporters split
    normals); ``inset``: the share by which the shell shrinks towards its centre (plates of one armour apart)."""
    normals = trimesh.Trimesh(V, FACES, process=False).vertex_normals
    used, local = np.unique(patch, return_inverse=True)
    local = local.reshape(-1, 3)
    base = V[used] + inset * (V[used].mean(0) - V[used])
    inner, outer = base + normals[used] * offset, base + normals[used] * (offset + thickness)
    n = len(used)
    edges = np.sort(np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]]), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    directed = np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]])
    rim = {tuple(e) for e in unique[count == 1]}
    border = np.array([e for e in directed if tuple(sorted(e)) in rim])
    rim_vertices, rim_index = np.unique(border, return_inverse=True)
    rim_index = rim_index.reshape(-1, 2)
    base = 2 * n
    r = len(rim_vertices)
    a, b = rim_index[:, 0], rim_index[:, 1]
    # the rim's edges run against the outer side's and with the inner side's: one consistent orientation
    walls = np.concatenate([np.stack([base + b, base + a, base + r + a], 1),
                            np.stack([base + b, base + r + a, base + r + b], 1)])
    vertices = np.concatenate([outer, inner, outer[rim_vertices], inner[rim_vertices]])
    faces = np.concatenate([local, local[:, ::-1] + n, walls])
    return vertices, faces


def plates(patches: dict[str, np.ndarray], V: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """Each skin patch (faces) cut into about ``count`` plates (k-means of its faces' centres, seeded), each
    plate its largest edge-connected part: lamellar armour."""
    from scipy.cluster.vq import kmeans2
    out = {}
    for name in sorted(patches):
        patch = patches[name]
        centres = V[patch].mean(axis=1)
        _, cluster = kmeans2(centres, count, seed=0, minit="++")
        for k in np.unique(cluster):
            faces = patch[cluster == k]
            mesh = trimesh.Trimesh(np.zeros((FACES.max() + 1, 3)), faces, process=False)
            groups = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(faces)))
            largest = faces[max(groups, key=len)]
            if len(largest) >= 4:
                out[f"{name}_{k}"] = largest
    return out


def armour(V: np.ndarray, patches: dict, rig: Rig, inset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, bone of each vertex) of the armour pieces over the skin patches (faces) on body ``V``,
    each bound to the joint that carries most of the skin under it."""
    W = rig.dense()
    parts_v, parts_f, bones, offset = [], [], [], 0
    for name in sorted(patches):
        patch = patches[name]
        v, f = shell(V, patch, inset=inset)
        bone = int(np.argmax(W[np.unique(patch)].sum(0)))
        parts_v.append(v), parts_f.append(f + offset), bones.append(np.full(len(v), bone))
        offset += len(v)
    return np.concatenate(parts_v), np.concatenate(parts_f), np.concatenate(bones)


# -- seams and the file ---------------------------------------------------------------------

def split_seams(V: np.ndarray, F: np.ndarray, island: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(file vertex -> template vertex (k,), faces into the file's vertices, UVs (k, 2)): one copy of a vertex per
    UV island (``island``: (m,) of each face) its faces lie in, the islands' front views packed in a grid."""
    keys = np.stack([F.ravel(), np.repeat(island, 3)], 1)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    of = unique[:, 0]  # np.unique sorts by vertex, then island: copies of a vertex next to each other
    faces = inverse.reshape(-1, 3)
    uv = np.zeros((len(of), 2))
    islands = np.unique(island)
    cols = int(np.ceil(np.sqrt(len(islands))))
    for k, i in enumerate(islands):
        members = unique[:, 1] == i
        P = V[of[members]][:, :2]
        lo, span = P.min(0), np.ptp(P, axis=0).max() or 1.0
        uv[members] = ((P - lo) / span * 0.9 + 0.05 + [k % cols, k // cols]) / cols
    return of, faces, uv


def to_cm(M: np.ndarray) -> np.ndarray:
    out = M.copy()
    out[..., :3, 3] *= CM
    return out


def character_glb(rig: Rig, body: tuple, armour_mesh: tuple | None, clips: list[tuple], fps: float = FPS,
                  names: tuple[str, str] = ("Body", "Skin")) -> bytes:
    """The GLB of a character bound in the T-pose: ``body`` (V_T (k, 3) m, faces, joints (k, 4), weights
    (k, 4), uv), ``armour_mesh`` (V_T, faces, bone (a,)) or None for a character of one mesh, with one animation
    per clip (poses, A-pose-relative, root offsets (F, 3) m, name), keyed at ``fps``, in centimetres under a
    0.01 Armature; ``names``: the body's mesh and material."""
    import pygltflib as g
    J = len(rig.names)
    bind = rig.world(t_pose(rig))  # joint world matrices of the bind pose, metres
    buf = GlbBuffer()
    V, F, joints, weights, uv = body
    joints = np.where(weights > 0, joints, 0)  # glTF: an unused influence is joint 0 with weight 0
    body_attr = g.Attributes(POSITION=buf.add((V * CM).astype(np.float32), g.VEC3, g.FLOAT, g.ARRAY_BUFFER, True),
                             TEXCOORD_0=buf.add(uv.astype(np.float32), g.VEC2, g.FLOAT, g.ARRAY_BUFFER),
                             JOINTS_0=buf.add(joints.astype(np.uint8), g.VEC4, g.UNSIGNED_BYTE, g.ARRAY_BUFFER),
                             WEIGHTS_0=buf.add(weights.astype(np.float32), g.VEC4, g.FLOAT, g.ARRAY_BUFFER))
    body_idx = buf.add(F.astype(np.uint32).reshape(-1), g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER)
    meshes = [g.Mesh(name=names[0], primitives=[g.Primitive(attributes=body_attr, indices=body_idx, material=0,
                                                            mode=g.TRIANGLES)])]
    if armour_mesh is not None:
        Va, Fa, bone = armour_mesh
        aj = np.zeros((len(Va), 4), np.uint8)
        aj[:, 0] = bone
        aw = np.zeros((len(Va), 4), np.float32)
        aw[:, 0] = 1
        armor_attr = g.Attributes(POSITION=buf.add((Va * CM).astype(np.float32), g.VEC3, g.FLOAT, g.ARRAY_BUFFER,
                                                   True),
                                  JOINTS_0=buf.add(aj, g.VEC4, g.UNSIGNED_BYTE, g.ARRAY_BUFFER),
                                  WEIGHTS_0=buf.add(aw, g.VEC4, g.FLOAT, g.ARRAY_BUFFER))
        armor_idx = buf.add(Fa.astype(np.uint32).reshape(-1), g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER)
        meshes.append(g.Mesh(name="Armor", primitives=[g.Primitive(attributes=armor_attr, indices=armor_idx,
                                                                   material=1, mode=g.TRIANGLES)]))
    ibm = np.linalg.inv(to_cm(bind)).astype(np.float32)
    inverse_bind = buf.add(ibm.transpose(0, 2, 1).reshape(J, 16), g.MAT4, g.FLOAT)

    def local_trs(G):
        local = np.stack([G[j] if rig.parents[j] < 0 else np.linalg.inv(G[rig.parents[j]]) @ G[j] for j in range(J)])
        local = to_cm(local)
        return local[:, :3, 3], Rotation.from_matrix(local[:, :3, :3]).as_quat()
    t_rest, q_rest = local_trs(bind)
    arm = J  # node index of the Armature; joints are nodes 0..J-1
    nodes = [g.Node(name=f"mixamorig:{rig.names[j]}", translation=[float(x) for x in t_rest[j]],
                    rotation=[float(x) for x in q_rest[j]],
                    children=[c for c in range(J) if rig.parents[c] == j] or None) for j in range(J)]
    meshes_at = [J + 1 + k for k in range(len(meshes))]
    nodes.append(g.Node(name="Armature", scale=[1 / CM] * 3, children=[0] + meshes_at))
    nodes += [g.Node(name=m.name, mesh=k, skin=0) for k, m in enumerate(meshes)]
    animations = []
    for poses, offsets, clip in clips:
        times = buf.add((np.arange(len(poses)) / fps).astype(np.float32), g.SCALAR, g.FLOAT, minmax=True)
        keys = [local_trs(rig.world(p, o)) for p, o in zip(poses, offsets)]
        samplers, channels = [], []
        for j in range(J):
            quats = np.array([q[j] for _, q in keys], np.float32)
            if np.abs(quats - q_rest[j]).max() < 1e-7 and len(poses) > 2:
                continue  # a joint the clip does not turn has no channel
            samplers.append(g.AnimationSampler(input=times, output=buf.add(quats, g.VEC4, g.FLOAT),
                                               interpolation="LINEAR"))
            channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                               target=g.AnimationChannelTarget(node=j, path="rotation")))
        root_t = np.array([t[0] for t, _ in keys], np.float32)
        samplers.append(g.AnimationSampler(input=times, output=buf.add(root_t, g.VEC3, g.FLOAT),
                                           interpolation="LINEAR"))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                           target=g.AnimationChannelTarget(node=0, path="translation")))
        animations.append(g.Animation(name=clip, samplers=samplers, channels=channels))
    materials = [g.Material(name=names[1], pbrMetallicRoughness=g.PbrMetallicRoughness(
                     baseColorFactor=[0.8, 0.62, 0.52, 1.0], metallicFactor=0.0, roughnessFactor=0.7)),
                 g.Material(name="Steel", pbrMetallicRoughness=g.PbrMetallicRoughness(
                     baseColorFactor=[0.55, 0.57, 0.6, 1.0], metallicFactor=0.9, roughnessFactor=0.35))]
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="shape-transfer tools/make_studio.py"), scene=0,
                   scenes=[g.Scene(nodes=[arm])], nodes=nodes, materials=materials,
                   meshes=meshes,
                   skins=[g.Skin(name="Armature", joints=list(range(J)), inverseBindMatrices=inverse_bind,
                                 skeleton=0)],
                   animations=animations)
    buf.attach(gltf)
    return b"".join(gltf.save_to_bytes())


def studio_character(rig: Rig, V: np.ndarray, patches: dict, island: np.ndarray, inset: float = 0.0
                     ) -> tuple[tuple, tuple]:
    """(body, armour over the skin ``patches``) of ``V`` (A-pose, metres) in the bind T-pose, as character_glb
    takes them."""
    bind = rig.world(t_pose(rig))
    Va, Fa, bone = armour(V, patches, rig, inset)
    aw = np.zeros((len(Va), 4))
    aw[:, 0] = 1
    aj = np.zeros((len(Va), 4), np.int64)
    aj[:, 0] = bone
    Va_t = rig.skin(Va, bind, aj, aw)
    of, faces, uv = split_seams(V, FACES, island)
    V_t = rig.skin(V, bind)
    return (V_t[of], faces, rig.joints[of], rig.weights[of], uv), (Va_t, Fa, bone)


FACES = np.zeros((0, 3), np.int64)  # the template's faces, set by main (shared by both bodies)


def main(argv=None) -> None:
    global FACES
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    anny = read_skinned((SKINNED / "character.glb").read_bytes(), "character.glb")
    FACES = anny.faces
    V_thin, V_big = anny.rest, read_mesh(SKINNED / "target_rest.glb")[0]
    seg = json.loads((SKINNED / "segmentation.json").read_text())
    labels, parts = np.asarray(seg["labels"]), seg["parts"]
    heads = -anny.inverse_bind[:, :3, 3]
    W = anny.weights.toarray()
    mass = W.sum(0)
    moved = (W.T @ (V_big - V_thin)) / np.maximum(mass, 1e-9)[:, None]
    for b in np.flatnonzero(mass < 1e-6):  # joints with no skin (anny's root) move as their children do
        kids = np.flatnonzero(anny.joint_parents == b)
        moved[b] = moved[kids].mean(0)
    thin, big = Rig(anny, heads), Rig(anny, heads + moved)
    selections = patch_selections(V_thin, labels, parts)
    patches = {name: patch_faces(v) for name, v in selections.items()}
    island = face_labels(FACES, labels)
    poses, offsets = animation(thin, V_thin, labels, parts)
    folder = args.out / NAME
    folder.mkdir(parents=True, exist_ok=True)
    source = studio_character(thin, V_thin, patches, island)
    write_bytes_atomic(folder / "character.glb", character_glb(thin, *source, [(poses, offsets, "HandOnHip")]))
    target = studio_character(big, V_big, patches, island)
    still = [t_pose(big)] * 2  # a character-only download: two keys of its bind pose
    big_poses, big_offsets = animation(big, V_big, labels, parts)
    write_bytes_atomic(folder / "target.glb", character_glb(big, *target, [(still, np.zeros((2, 3)), "Idle"),
                                                                          (big_poses, big_offsets, "HandOnHip")]))
    info = {"name": NAME,
            "description": "anny's thin body as a Mixamo download: Mixamo joint names, bound in a T-pose, "
                           "centimetres under a 0.01 Armature, vertices split along UV seams, a second mesh of "
                           "rigid armour (chest plate, belt, bracers, shin guards); its right hand goes onto its "
                           "right hip while its knees bend. Target: anny's big body made the same way, with a "
                           "still 'Idle' animation.",
            "fps": FPS, "frames": FRAMES, "up": "y", "ground": "auto",
            "files": {"character.glb": "skinned, animated source (clip HandOnHip)",
                      "target.glb": "skinned target (its bind pose is its rest); clips Idle (still) and HandOnHip"},
            "body_vertices": {"template": int(len(V_thin)), "file": int(len(source[0][0]))},
            "armour_pieces": sorted(selections), "joints": len(thin.names)}
    (folder / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    sizes = {p.name: round(p.stat().st_size / 1e6, 2) for p in folder.iterdir()}
    print(f"{folder}: {FRAMES} frames, {len(source[0][0])} body vertices, MB {sizes}")
    soldier(args.out / SOLDIER, anny, thin, big, V_thin, V_big, patches, island)


def soldier(folder: Path, anny, thin: Rig, big: Rig, V_thin, V_big, patches: dict, island) -> None:
    """examples/studio/soldier_walk/: the two characters in lamellar armour (each shell cut into plates, 36 in
    all), the thin one walking (anny's walk on its Mixamo rig), the big one still (Idle)."""
    lamellae = plates(patches, V_thin, PLATES)
    walk, offsets, fps = anny_walk(anny, thin)
    folder.mkdir(parents=True, exist_ok=True)
    source = studio_character(thin, V_thin, lamellae, island, PLATE_INSET)
    write_bytes_atomic(folder / "soldier.glb", character_glb(thin, *source, [(walk, offsets, "Walk")], fps))
    target = studio_character(big, V_big, lamellae, island, PLATE_INSET)
    write_bytes_atomic(folder / "soldier_big.glb", character_glb(big, *target, [([t_pose(big)] * 2, np.zeros((2, 3)),
                                                                                "Idle")]))
    info = {"name": SOLDIER,
            "description": "the studio characters in lamellar armour: every shell cut into plates (k-means of the "
                           "skin under it), each plate bound to its own bone, apart by an inset; the thin one "
                           "walks (anny's bundled walk cycle on its Mixamo rig). Target: the big one, still.",
            "fps": fps, "frames": len(walk), "up": "y", "ground": "auto",
            "files": {"soldier.glb": "skinned, animated source (clip Walk)",
                      "soldier_big.glb": "skinned target (clip Idle, still)"},
            "armour_pieces": len(lamellae), "joints": len(thin.names)}
    (folder / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"{folder}: {len(walk)} frames, {len(lamellae)} plates")


if __name__ == "__main__":
    main()
