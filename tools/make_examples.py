"""Generate the bundled example cases under ``examples/`` from the ``anny`` body model.

Usage (needs the optional ``fixtures`` dependencies: ``pip install -e .[fixtures]``)::

    python tools/make_examples.py                # every case
    python tools/make_examples.py hand_on_belly  # only the named cases
    python tools/make_examples.py --out DIR      # somewhere else than examples/

``tools/make_heldout.py`` reuses this module with its own case table (bench/heldout/).

Each case is a source body in a pose, and a target body given the same joint rotations
(the naive skeletal transfer the solver has to improve on). See ``examples/README.md``
for the cases and the file format, and ``solver/io/cases.py`` for the loader.

How the meshes are made (all in metres, converted from anny's Z-up frame to Y up with
``(x, y, z) -> (x, z, -y)``; in the output frame +X is the character's left, +Y up and
the character faces +Z):

* Shape: ``anny.Anny(...)`` with the phenotype parameters of the case (gender 0 = male,
  1 = female; age 0.667 = 25 years, 1 = 90 years; muscle, weight, height, proportions in
  0..1). The rest mesh is the model's unposed mesh, its A-pose.
* Placement: each body is translated vertically so that its rest mesh's lowest point
  (the soles) is at y = 0; nothing else is moved per mesh.
* Pose: our own forward kinematics on anny's rig (its rest bone heads and skinning
  weights), because anny's zero pose is its *reference* pose, not its rest pose (they
  differ by ~1 cm). A pose is a rotation vector per bone, in degrees, about the bone's
  head, in the rest frame's axes carried along by the parent bone (anny calls this
  ``local-ref``), so zero rotations give the rest mesh exactly. Vertices are skinned by
  anny's linear blend skinning weights. ``check_against_anny`` verifies that anny's own
  forward pass, given the same bone transforms, gives the same vertices.
* Root: the posed source is moved vertically so its lowest point is back on y = 0; the
  naive target gets that vertical root offset scaled by its hip-height ratio, as
  skeletal retargeting scales root motion.
* Contacts: for contact poses a few joint angles are tuned by gradient descent (torch
  autograd) until the intended surfaces touch without penetrating; the figures written
  to case.json are then measured exactly (point-to-triangle distances, pseudonormal
  signs) with libigl.

The generator is deterministic: fixed initial angles, fixed iteration counts, float64,
and the tuned angles are rounded to 0.01 degree before the meshes are made.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # for bench.render and solver when run as a script

from solver.segmentation import connected_labels  # noqa: E402

OUT_DIR = ROOT / "examples"
DTYPE = torch.float64
# anny Z up -> ours Y up: (x, y, z) -> (x, z, -y), as a matrix acting on column vectors.
ZUP_TO_YUP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], dtype=DTYPE)

# --------------------------------------------------------------------------------------
# Segmentation: 17 parts and their hierarchy (solver/segmentation format).
# --------------------------------------------------------------------------------------

PARTS = ["hips", "belly", "chest", "neck", "head",
         "upper_arm_l", "forearm_l", "hand_l", "upper_arm_r", "forearm_r", "hand_r",
         "thigh_l", "shin_l", "foot_l", "thigh_r", "shin_r", "foot_r"]
PARENTS = {"belly": "hips", "chest": "belly", "neck": "chest", "head": "neck",
           "upper_arm_l": "chest", "forearm_l": "upper_arm_l", "hand_l": "forearm_l",
           "upper_arm_r": "chest", "forearm_r": "upper_arm_r", "hand_r": "forearm_r",
           "thigh_l": "hips", "shin_l": "thigh_l", "foot_l": "shin_l",
           "thigh_r": "hips", "shin_r": "thigh_r", "foot_r": "shin_r"}


def bone_part(bone: str) -> str:
    """The body part an anny bone's skinning weights count towards."""
    if bone in ("root", "pelvis.L", "pelvis.R", "spine05"):
        return "hips"
    if bone in ("spine04", "spine03"):
        return "belly"
    if bone in ("spine02", "spine01") or bone.startswith(("clavicle", "shoulder01")):
        return "chest"
    if bone.startswith("neck"):
        return "neck"
    if bone in ("head", "eye.L", "eye.R") or bone.startswith(("jaw", "tongue")):
        return "head"
    side = bone[-1].lower()  # bones are suffixed .L / .R
    for prefix, part in (("upperarm", "upper_arm"), ("lowerarm", "forearm"),
                         ("wrist", "hand"), ("finger", "hand"), ("metacarpal", "hand"),
                         ("upperleg", "thigh"), ("lowerleg", "shin"),
                         ("foot", "foot"), ("toe", "foot")):
        if bone.startswith(prefix):
            return f"{part}_{side}"
    raise KeyError(f"no body part for bone {bone!r}")


def vertex_adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) symmetric 0/1 vertex adjacency of a triangle mesh."""
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    adj = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    adj = ((adj + adj.T) > 0).astype(np.int8)
    return adj.tocsr()


def part_components(adj: sp.csr_matrix, labels: np.ndarray, part: int,
                    mask: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """Connected components of the vertices labelled ``part`` (restricted to ``mask``),
    on the edge graph restricted to them: (count, per-vertex component or -1)."""
    sel = labels == part
    if mask is not None:
        sel &= mask
    idx = np.flatnonzero(sel)
    comp = np.full(len(labels), -1)
    if len(idx) == 0:
        return 0, comp
    count, sub = connected_components(adj[idx][:, idx], directed=False)
    comp[idx] = sub
    return count, comp


def segment(model, rest_vertices: np.ndarray, faces: np.ndarray) -> dict:
    """17-part segmentation from anny's skinning weights.

    Each vertex takes the part whose bones hold the largest *sum* of its skinning
    weights (argmax over bones, then grouping, leaves the hips a thin belt: the crotch
    and buttocks are argmax-weighted to ``upperleg01``; summing per part puts them in
    the hips, the way the paper's segmentation has it). Then every part is made one
    edge-connected region (solver.segmentation.connected_labels, as a skinned upload's
    weight segmentation is): small islands of a part go to the neighbouring part they
    share most edges with. Separate mesh components (eyes, teeth, tongue) take the part
    of the nearest body-surface vertex (the head).

    Args:
        model: the anny model (its bone labels and skinning weights).
        rest_vertices: (n, 3) rest positions of any body, metres.
        faces: (m, 3) triangles.
    Returns:
        {"parts", "labels" (n,) list, "parents", "root"}.
    """
    n = len(rest_vertices)
    weights = dense_skinning_weights(model).numpy()  # (n, J)
    grouping = np.zeros((len(model.bone_labels), len(PARTS)))
    for b, bone in enumerate(model.bone_labels):
        grouping[b, PARTS.index(bone_part(bone))] = 1.0
    labels = connected_labels(np.argmax(weights @ grouping, axis=1), rest_vertices, faces, max_rounds=10)

    adj = vertex_adjacency(faces, n)
    _, mesh_comp = connected_components(adj, directed=False)
    body = mesh_comp == np.bincount(mesh_comp).argmax()  # the skin; others are eyes etc.
    for p, name in enumerate(PARTS):
        count, _ = part_components(adj, labels, p, body)
        assert count == 1, f"part {name} has {count} skin regions"
    return {"parts": PARTS, "labels": labels.tolist(), "parents": PARENTS, "root": "hips"}


# --------------------------------------------------------------------------------------
# Body model: shape, rig, forward kinematics, skinning.
# --------------------------------------------------------------------------------------

def load_model():
    """The anny full-body model (13,718 vertices, 104 bones) with torch LBS skinning,
    so everything below is differentiable and runs without NVIDIA Warp."""
    import anny
    return anny.Anny(skinning_method="lbs")


_WEIGHTS_CACHE: dict[int, torch.Tensor] = {}


def dense_skinning_weights(model) -> torch.Tensor:
    """(n, J) float64 skinning weights, rows summing to 1."""
    key = id(model)
    if key not in _WEIGHTS_CACHE:
        n, j = model.vertex_bone_weights.shape[0], model.bone_count
        w = torch.zeros(n, j, dtype=DTYPE)
        w.scatter_add_(1, model.vertex_bone_indices.long(), model.vertex_bone_weights.to(DTYPE))
        _WEIGHTS_CACHE[key] = w
    return _WEIGHTS_CACHE[key]


@dataclass
class Body:
    """A shaped anny body in its rest (A) pose, Y up, soles on y = 0."""
    params: dict
    rest: torch.Tensor         # (n, 3) rest vertices, metres
    heads: torch.Tensor        # (J, 3) rest bone heads (joint centres), metres
    offset: torch.Tensor       # (3,) translation added to anny's output (soles on y = 0)
    height: float = 0.0        # rest height, metres
    mass: float = 0.0          # volume * 980 kg/m^3 (anny.Anthropometry's estimate)
    extra: dict = field(default_factory=dict)

    @property
    def hip_height(self) -> float:
        """Height of the mean of the two hip joints (upperleg01.L/R heads), metres."""
        return float(self.extra["hip_height"])


def make_body(model, params: dict) -> Body:
    """Shape the model with anny phenotype ``params`` (gender, age, muscle, weight,
    height, proportions in 0..1) and return it in its rest pose, Y up, soles at y = 0."""
    with torch.no_grad():
        out = model(phenotype_kwargs=params)
    rest = out["rest_vertices"][0].to(DTYPE) @ ZUP_TO_YUP.T
    heads = out["rest_bone_heads"][0].to(DTYPE) @ ZUP_TO_YUP.T
    offset = torch.tensor([0.0, -float(rest[:, 1].min()), 0.0], dtype=DTYPE)
    rest, heads = rest + offset, heads + offset
    faces = model.faces.long()
    tri = rest[faces]
    volume = float((torch.cross(tri[:, 0], tri[:, 1], dim=1) * tri[:, 2]).sum() / 6.0)
    labels = model.bone_labels
    hips = heads[[labels.index("upperleg01.L"), labels.index("upperleg01.R")]].mean(0)
    return Body(params=dict(params), rest=rest, heads=heads, offset=offset,
                height=float(rest[:, 1].max() - rest[:, 1].min()), mass=abs(volume) * 980.0,
                extra={"hip_height": float(hips[1])})


def rotvec_deg_to_matrix(rotvec_deg: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors in degrees -> (..., 3, 3) rotation matrices."""
    import roma
    return roma.rotvec_to_rotmat(torch.deg2rad(rotvec_deg))


def bone_transforms(model, body: Body, pose: dict[str, torch.Tensor],
                    root_offset: torch.Tensor | None = None) -> torch.Tensor:
    """Forward kinematics: (J, 3, 4) world transforms mapping rest to posed positions.

    ``pose`` maps bone names to (3,) rotation vectors in degrees, about the bone's rest
    head, in the rest frame's axes as carried by the parent bone: T_c = T_p o R_c about
    h_c. Bones not named stay rigid with their parent. ``root_offset`` (3,) translates
    the whole body afterwards (metres).
    """
    parents = model.bone_parents
    eye = torch.eye(3, dtype=DTYPE)
    rot = [eye] * len(parents)
    trans = [torch.zeros(3, dtype=DTYPE)] * len(parents)
    for b, name in enumerate(model.bone_labels):
        local = rotvec_deg_to_matrix(pose[name]) if name in pose else eye
        h = body.heads[b]
        # Rotation about the joint centre h: x -> local (x - h) + h.
        local_t = h - local @ h
        p = parents[b]
        if p < 0:
            rot[b], trans[b] = local, local_t
        else:
            assert p < b, "anny's bones are listed parents first"
            rot[b] = rot[p] @ local
            trans[b] = rot[p] @ local_t + trans[p]
    rot_t, trans_t = torch.stack(rot), torch.stack(trans)
    if root_offset is not None:
        trans_t = trans_t + root_offset
    return torch.cat([rot_t, trans_t[:, :, None]], dim=2)


def skin(model, body: Body, transforms: torch.Tensor) -> torch.Tensor:
    """Linear blend skinning of the body's rest vertices: (n, 3) posed, metres."""
    weights = dense_skinning_weights(model)
    blended = (weights @ transforms.reshape(len(transforms), 12)).reshape(-1, 3, 4)
    return torch.einsum("nij,nj->ni", blended[:, :, :3], body.rest) + blended[:, :, 3]


def pose_body(model, body: Body, pose: dict, root_offset=None) -> torch.Tensor:
    """(n, 3) vertices of ``body`` in ``pose`` (see ``bone_transforms``)."""
    pose_t = {k: torch.as_tensor(v, dtype=DTYPE) for k, v in pose.items()}
    if root_offset is not None:
        root_offset = torch.as_tensor(root_offset, dtype=DTYPE)
    return skin(model, body, bone_transforms(model, body, pose_t, root_offset))


def check_against_anny(model, body: Body, pose: dict) -> float:
    """Max distance (metres) between our posed vertices and anny's own forward pass
    given the same bone transforms as world bone poses (pose_parameterization='world')."""
    with torch.no_grad():
        ours = pose_body(model, body, pose)
        transforms = bone_transforms(model, body, {k: torch.as_tensor(v, dtype=DTYPE)
                                                   for k, v in pose.items()})
        # Back to anny's frame without our offset: T_anny = C^-1 [T (C x + o)] - C^-1 o.
        c, o = ZUP_TO_YUP, body.offset
        rot = c.T @ transforms[:, :, :3] @ c
        trans = (c.T @ (transforms[:, :, :3] @ o + transforms[:, :, 3] - o)[:, :, None])[:, :, 0]
        rest_poses = model(phenotype_kwargs=body.params)["rest_bone_poses"][0].to(DTYPE)
        t_h = torch.eye(4, dtype=DTYPE).repeat(len(rot), 1, 1)
        t_h[:, :3, :3], t_h[:, :3, 3] = rot, trans
        world = (t_h @ rest_poses)[None]
        theirs = model(pose_parameters=world, phenotype_kwargs=body.params,
                       pose_parameterization="world")["vertices"][0].to(DTYPE)
        theirs = theirs @ c.T + o
    return float((ours - theirs).norm(dim=1).max())


# --------------------------------------------------------------------------------------
# Exact measures (numpy + libigl).
# --------------------------------------------------------------------------------------

def part_faces(faces: np.ndarray, labels: np.ndarray, part: int) -> np.ndarray:
    """Faces whose three vertices are all in ``part`` (seam faces belong to neither)."""
    return faces[(labels[faces] == part).all(axis=1)]


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a triangle set, each an array of vertex indices in the order
    of the faces' own edges (so a fan on it closes the set with consistent winding)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = {(int(u), int(v)) for u, v in edges}
    nxt = {}
    for u, v in key:
        if (v, u) not in key:  # used once: a boundary edge
            nxt[u] = v
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, u = [], start
        while u not in seen and u in nxt:
            seen.add(u)
            loop.append(u)
            u = nxt[u]
        loops.append(np.array(loop))
    return loops


def capped(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close a part's triangle set by a fan from each boundary loop's centroid:
    (vertices + centroids, faces + fans), for inside tests."""
    verts, tris = [vertices], [faces]
    base = len(vertices)
    for loop in boundary_loops(faces):
        c = base + len(verts) - 1
        verts.append(vertices[loop].mean(0, keepdims=True))
        tris.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), c)], axis=1))
    return np.concatenate(verts), np.concatenate(tris)


def pair_measure(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray,
                 a: int, b: int) -> tuple[float, float]:
    """Surface distance and penetration between parts ``a`` and ``b``, metres.

    Returns (min_distance, penetration): the smallest vertex-to-surface distance between
    the two parts, both ways (0 if some vertex of one lies inside the other), and the
    depth of the deepest vertex of one part inside the other, 0 if none. "Inside" is
    the winding number (> 0.5) of the other part closed by fans on its seams (see
    ``capped``); depth is the distance to that part's own surface."""
    import igl
    best_d, depth = np.inf, 0.0
    for p, q in ((a, b), (b, a)):
        pts = vertices[labels == p]
        fq = part_faces(faces, labels, q)
        dist2, _, _ = igl.point_mesh_squared_distance(pts, vertices, fq)
        dist = np.sqrt(dist2)
        best_d = min(best_d, float(dist.min()))
        close = dist < 0.1  # the winding number only matters near the part
        if close.any():
            cv, cf = capped(vertices, fq)
            wn = igl.winding_number(cv, cf, pts[close])
            inside = wn > 0.5
            if inside.any():
                depth = max(depth, float(dist[close][inside].max()))
    return (0.0 if depth > 0 else best_d), depth


def adjacent(a: str, b: str) -> bool:
    """True for parts that share a seam (parent and child)."""
    return PARENTS.get(a) == b or PARENTS.get(b) == a


def near_pairs(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray,
               within: float) -> dict[str, dict]:
    """Every non-adjacent part pair closer than ``within`` metres:
    {"a-b": {"distance": m, "penetration": m}}, sorted by part order."""
    boxes = [(vertices[labels == p].min(0), vertices[labels == p].max(0)) for p in range(len(PARTS))]
    found = {}
    for i in range(len(PARTS)):
        for j in range(i + 1, len(PARTS)):
            if adjacent(PARTS[i], PARTS[j]):
                continue
            gap = np.maximum(boxes[i][0] - boxes[j][1], boxes[j][0] - boxes[i][1]).max()
            if gap > within:
                continue  # bounding boxes too far apart
            dist, pen = pair_measure(vertices, faces, labels, i, j)
            if dist < within:
                found[f"{PARTS[i]}-{PARTS[j]}"] = {"distance": round(dist, 4),
                                                   "penetration": round(pen, 4)}
    return found


# --------------------------------------------------------------------------------------
# Pose tuning: a few joint angles, gradient descent on a contact objective.
# --------------------------------------------------------------------------------------

# Mirroring a pose across the plane x = 0 maps a rotation vector (rx, ry, rz) to
# (rx, -ry, -rz) (rotation vectors are pseudo-vectors).
MIRROR_ROTVEC = torch.tensor([1.0, -1.0, -1.0], dtype=DTYPE)


def mirror_bone(bone: str) -> str:
    """The other side's bone name: 'upperarm01.L' <-> 'upperarm01.R'."""
    if bone.endswith(".L"):
        return bone[:-2] + ".R"
    if bone.endswith(".R"):
        return bone[:-2] + ".L"
    raise ValueError(f"{bone} has no side")


def mirrored(pose: dict) -> dict:
    """``pose`` plus every sided bone's mirror image (the other side copies it)."""
    out = dict(pose)
    for bone, rotvec in pose.items():
        if bone.endswith((".L", ".R")):
            out[mirror_bone(bone)] = [rotvec[0], -rotvec[1], -rotvec[2]]
    return out


@dataclass
class Joint:
    """A tuned joint: ``bone`` with a 3-DOF rotation vector, or a 1-DOF hinge about
    ``axis`` (a unit (3,) vector in rest axes), starting from ``init`` degrees."""
    bone: str
    init: list[float] | float
    axis: list[float] | None = None
    mirror: bool = False  # also drive the other side's bone, mirrored across x = 0

    def rotvec(self, value: torch.Tensor) -> torch.Tensor:
        """(3,) rotation vector in degrees from the joint's free parameter(s)."""
        if self.axis is None:
            return value
        return value * torch.as_tensor(self.axis, dtype=DTYPE)


@dataclass
class Goal:
    """Contact (``gap`` ~ 0) or clearance (``gap`` > 0) wanted between the vertices
    ``patch`` of a moving part and the surface of the vertices ``region``, metres.
    The ``k`` patch vertices nearest to the region are pulled to ``gap``."""
    patch: np.ndarray
    region: np.ndarray
    gap: float = 0.002
    k: int = 30
    weight: float = 1.0


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(n, 3) area-weighted unit vertex normals of a triangle mesh."""
    tri = vertices[faces]
    fn = torch.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], dim=1)
    vn = torch.zeros_like(vertices).index_add_(0, faces.reshape(-1), fn.repeat_interleave(3, 0))
    return vn / vn.norm(dim=1, keepdim=True).clamp_min(1e-12)


def signed_gap(points: torch.Tensor, surface: torch.Tensor, normals: torch.Tensor):
    """Signed distance of (p, 3) ``points`` to the surface sampled by the (s, 3) vertices
    ``surface`` with (s, 3) outward ``normals``: the offset along the nearest vertex's
    normal (negative inside), and the Euclidean distance to that vertex. Good to a few
    millimetres near the surface, which is all the tuning needs."""
    d = torch.cdist(points, surface)
    dist, nearest = d.min(dim=1)
    offset = ((points - surface[nearest]) * normals[nearest]).sum(dim=1)
    return offset, dist


def goal_energy(v: torch.Tensor, normals: torch.Tensor, goals: list[Goal],
                coarse: bool) -> torch.Tensor:
    """Energy of ``goals`` on posed vertices (n, 3) with vertex normals (n, 3).

    ``coarse``: aim each patch as a whole: its centroid 2 cm + gap out from the region's
    central vertex along its normal, and its mean normal facing that normal (an IK-like, smooth energy that brings a hand near its target from far).
    Otherwise: the ``k`` patch vertices nearest the region at ``gap`` from it."""
    energy = torch.zeros((), dtype=DTYPE)
    for g in goals:
        patch, region = torch.as_tensor(g.patch), torch.as_tensor(g.region)
        if coarse:
            # The region vertex nearest its centroid: on the surface, unlike the centroid
            # of a curved region, which lies inside the body.
            centre = region[(v[region] - v[region].mean(0)).norm(dim=1).argmin()]
            n_region = normals[centre]
            aim = v[centre] + n_region * (g.gap + 0.02)
            n_patch = normals[patch].mean(0)
            n_patch = n_patch / n_patch.norm()
            energy = energy + g.weight * (1e4 * ((v[patch].mean(0) - aim) ** 2).sum()
                                          + 10.0 * (1.0 + n_patch @ n_region))
            continue
        offset, dist = signed_gap(v[patch], v[region], normals[region])
        # Near the surface the offset along the normal is the accurate distance; far
        # from it a point can lie in a tangent plane, so use the Euclidean distance.
        gap = torch.where(dist < 0.015, offset, dist)
        best = torch.topk(gap.abs(), min(g.k, len(gap)), largest=False).indices
        energy = energy + g.weight * ((gap[best] - g.gap) ** 2).mean() * 1e4
    return energy


def tune_pose(model, body: Body, faces: np.ndarray, base_pose: dict, joints: list[Joint],
              goals: list[Goal], movers: np.ndarray, obstacles: np.ndarray,
              steps: int = 250, coarse_steps: int = 150, lr: float = 1.0,
              fine_lr: float = 0.3, reg: float = 2e-4, clearance: float = 0.001) -> dict:
    """Tune ``joints`` (on top of ``base_pose``) so the ``goals`` hold and the vertices
    ``movers`` do not enter the surface sampled by the vertices ``obstacles``.

    Two phases of Adam with a cosine step decay, fixed step counts (deterministic):
    ``coarse_steps`` at ``lr`` on the coarse goal energy alone (see ``goal_energy``),
    then ``steps`` at ``fine_lr`` on the fine goal energy plus a penetration penalty
    30 * relu(clearance - offset)^2 on movers within 4 cm of the obstacles. Both add
    ``reg`` |angles - init|^2 (degrees) to stay near the hand-made starting pose.
    Returns the full pose {bone: [rx, ry, rz] degrees}, tuned angles rounded to 0.01.
    """
    faces_t = torch.as_tensor(faces, dtype=torch.long)
    params = [torch.tensor(j.init, dtype=DTYPE, requires_grad=True) for j in joints]
    inits = [p.detach().clone() for p in params]
    base = {k: torch.as_tensor(v, dtype=DTYPE) for k, v in base_pose.items()}
    movers_t, obstacles_t = torch.as_tensor(movers), torch.as_tensor(obstacles)

    def current_pose():
        pose = dict(base)
        for j, p in zip(joints, params):
            pose[j.bone] = j.rotvec(p)
            if j.mirror:
                pose[mirror_bone(j.bone)] = pose[j.bone] * MIRROR_ROTVEC
        return pose

    # The fine phase is a local refinement: smaller steps, so the penetration penalty
    # nudges the limb out instead of throwing it away from its goal.
    for coarse, n_steps, rate in ((True, coarse_steps, lr), (False, steps, fine_lr)):
        if n_steps == 0:
            continue
        # beta2 = 0.9: the penetration penalty starts orders of magnitude above the goal
        # energy; Adam's default second-moment memory (0.999) would then stall the goal.
        opt = torch.optim.Adam(params, lr=rate, betas=(0.9, 0.9))
        # Cosine decay so the last steps settle instead of jittering by ~rate degrees.
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, n_steps, eta_min=rate * 0.01)
        for _ in range(n_steps):
            opt.zero_grad()
            v = skin(model, body, bone_transforms(model, body, current_pose()))
            normals = vertex_normals(v.detach(), faces_t)
            energy = goal_energy(v, normals, goals, coarse)
            if not coarse:
                offset, dist = signed_gap(v[movers_t], v[obstacles_t], normals[obstacles_t])
                near = dist < 0.04
                energy = energy + 30 * 1e4 * (torch.relu(clearance - offset[near]) ** 2).sum()
            for p, p0 in zip(params, inits):
                energy = energy + reg * ((p - p0) ** 2).sum()
            energy.backward()
            opt.step()
            sched.step()

    pose = {k: [round(float(x), 2) for x in v] for k, v in base_pose.items()}
    for j, p in zip(joints, params):
        rotvec = j.rotvec(p.detach().round(decimals=2))
        pose[j.bone] = [round(float(x), 2) for x in rotvec]
        if j.mirror:
            pose[mirror_bone(j.bone)] = [round(float(x), 2) for x in rotvec * MIRROR_ROTVEC]
    return pose


# --------------------------------------------------------------------------------------
# Vertex selections on the rest mesh, for tuning goals.
# --------------------------------------------------------------------------------------

@dataclass
class Context:
    """What the case builders share: the model, its faces (m, 3) and segmentation."""
    model: object
    faces: np.ndarray
    labels: np.ndarray   # (n,) part index per vertex

    def part(self, *names: str) -> np.ndarray:
        """Vertex indices of the named parts."""
        return np.flatnonzero(np.isin(self.labels, [PARTS.index(n) for n in names]))

    def facing(self, body: Body, names: tuple[str, ...], direction, cos: float = 0.5,
               where=None) -> np.ndarray:
        """Vertices of the parts ``names`` whose rest normal is within acos(cos) of
        ``direction`` (3,), optionally filtered by ``where(rest_positions) -> bool``."""
        idx = self.part(*names)
        normals = vertex_normals(body.rest, torch.as_tensor(self.faces)).numpy()[idx]
        d = np.asarray(direction, dtype=float)
        keep = normals @ (d / np.linalg.norm(d)) > cos
        if where is not None:
            keep &= where(body.rest.numpy()[idx])
        return idx[keep]

    def head(self, body: Body, bone: str) -> np.ndarray:
        """(3,) rest head of ``bone``, metres."""
        return body.heads[self.model.bone_labels.index(bone)].numpy()

    def palm_normal(self, body: Body, side: str) -> np.ndarray:
        """(3,) unit normal the palm of hand ``side`` ('L'/'R') faces at rest.

        The rest fingers are slightly curled towards the palm: the normal is the mean
        of the four fingers' tip offsets (last phalanx head - first phalanx head)
        perpendicular to the hand's axis (wrist -> middle-finger base)."""
        f = self.head(body, f"finger3-1.{side}") - self.head(body, f"wrist.{side}")
        f /= np.linalg.norm(f)
        curl = sum(self.head(body, f"finger{k}-3.{side}") - self.head(body, f"finger{k}-1.{side}")
                   for k in (2, 3, 4, 5))
        n = curl - f * (curl @ f)
        return n / np.linalg.norm(n)

    def palm(self, body: Body, side: str, cos: float = 0.6) -> np.ndarray:
        """Palm-side vertices of hand ``side`` (palm and finger pads)."""
        return self.facing(body, (f"hand_{side.lower()}",), self.palm_normal(body, side), cos)


# --------------------------------------------------------------------------------------
# Cases.
# --------------------------------------------------------------------------------------

@dataclass
class CaseSpec:
    """One example: bodies, a starting pose, and how to tune it (``tune(ctx, body,
    pose) -> pose`` on the source body) so its intended contacts hold."""
    name: str
    description: str
    source: dict
    target: dict
    pose: dict                     # {bone: [rx, ry, rz] degrees}, see bone_transforms
    pose_description: str
    intended_contacts: list[list[str]] = field(default_factory=list)
    naive_is_ground_truth: bool = False
    tune: object = None


def place_posed(source_pose: np.ndarray, target_pose: np.ndarray, src: Body, tgt: Body):
    """Put the posed source's lowest point on y = 0 and give the naive target the same
    vertical root offset scaled by the hip-height ratio. Returns both and the offsets."""
    dy = -float(source_pose[:, 1].min())
    dy_t = dy * tgt.hip_height / src.hip_height
    return source_pose + [0, dy, 0], target_pose + [0, dy_t, 0], dy, dy_t


def build_case(ctx: Context, spec: CaseSpec, seg: dict, out_root: Path) -> dict:
    """Make, measure and write one case folder; returns its case.json content."""
    t0 = time.time()
    src, tgt = make_body(ctx.model, spec.source), make_body(ctx.model, spec.target)
    pose = dict(spec.pose)
    if spec.tune is not None:
        pose = spec.tune(ctx, src, pose)
    with torch.no_grad():
        sp_v = pose_body(ctx.model, src, pose).numpy()
        tp_v = pose_body(ctx.model, tgt, pose).numpy()
    sp_v, tp_v, dy, dy_t = place_posed(sp_v, tp_v, src, tgt)
    meshes = {"source_rest": src.rest.numpy(), "source_pose": sp_v,
              "target_rest": tgt.rest.numpy(), "target_pose_naive": tp_v}
    meshes = {k: v.astype(np.float32) for k, v in meshes.items()}
    faces = ctx.faces.astype(np.int32)

    measured, naive = {}, {}
    for a, b in spec.intended_contacts:
        ia, ib = PARTS.index(a), PARTS.index(b)
        for store, key in ((measured, "source_pose"), (naive, "target_pose_naive")):
            dist, pen = pair_measure(meshes[key].astype(np.float64), ctx.faces, ctx.labels, ia, ib)
            store[f"{a}-{b}"] = {"distance": round(dist, 4), "penetration": round(pen, 4)}

    info = {
        "name": spec.name,
        "description": spec.description,
        "up": "y",
        "ground": "auto",
        "naive_is_ground_truth": spec.naive_is_ground_truth,
        "intended_contacts": spec.intended_contacts,
        # Intended pairs in source_pose: min surface distance (0 when crossing), metres.
        "measured_contacts": {k: v["distance"] for k, v in measured.items()},
        "measured_penetration": {k: v["penetration"] for k, v in measured.items()},
        # The same pairs in the naive target, and every non-adjacent pair closer than
        # 2 cm in each posed mesh ({"distance", "penetration"}, metres).
        "naive_target_contacts": naive,
        "near_pairs_source_pose": near_pairs(meshes["source_pose"].astype(np.float64),
                                             ctx.faces, ctx.labels, 0.02),
        "near_pairs_target_pose_naive": near_pairs(meshes["target_pose_naive"].astype(np.float64),
                                                   ctx.faces, ctx.labels, 0.02),
        "source": body_info(src),
        "target": body_info(tgt),
        "pose": {
            "description": spec.pose_description,
            "convention": "rotation vector in degrees per anny bone, about the bone's rest "
                          "head, in the rest frame's axes (Y up, +X = character's left, "
                          "+Z = forward) carried by the parent bone; unlisted bones keep "
                          "their parent's motion",
            "rotations": pose,
            "root_offset_y": {"source": round(dy, 4), "target": round(dy_t, 4)},
        },
    }
    folder = out_root / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(folder / "case.npz", faces=faces, **meshes)
    (folder / "segmentation.json").write_text(json.dumps(seg))
    (folder / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    write_preview(folder / "preview.png", spec.name, meshes, faces, ctx.labels)
    print(f"{spec.name}: {time.time() - t0:.1f}s  measured={info['measured_contacts']} "
          f"pen={info['measured_penetration']} naive={naive}")
    return info


def body_info(body: Body) -> dict:
    """anny shape parameters and a few measures of a body, for case.json."""
    return {"anny_phenotype": body.params, "height_m": round(body.height, 3),
            "mass_kg_estimate": round(body.mass, 1)}


PART_COLORS = np.array([
    [0.85, 0.75, 0.55], [0.95, 0.80, 0.45], [0.65, 0.80, 0.90], [0.90, 0.65, 0.80],
    [0.85, 0.85, 0.80], [0.45, 0.70, 0.45], [0.55, 0.55, 0.85], [0.90, 0.55, 0.45],
    [0.45, 0.70, 0.45], [0.55, 0.55, 0.85], [0.90, 0.55, 0.45], [0.50, 0.75, 0.75],
    [0.80, 0.60, 0.40], [0.60, 0.50, 0.70], [0.50, 0.75, 0.75], [0.80, 0.60, 0.40],
    [0.60, 0.50, 0.70]])


def write_preview(path: Path, name: str, meshes: dict, faces: np.ndarray,
                  labels: np.ndarray) -> None:
    """preview.png: the four meshes, front and side, coloured by body part."""
    from bench.render import render_views
    colors = PART_COLORS[labels]
    panels = [{"vertices": meshes[k], "faces": faces, "title": k, "vertex_colors": colors}
              for k in ("source_rest", "source_pose", "target_rest", "target_pose_naive")]
    render_views(panels, path, title=name, dpi=60)


# Pose building blocks, degrees. Arms: rotation about Z lowers the left arm from the
# A-pose (negative) and about X swings it (negative = forward); legs: about X, negative
# = hip flexion (leg forward), positive at the knee = flexion (shin back).
STEP_POSE = {
    "upperleg01.L": [-24.0, 0.0, -2.0], "lowerleg01.L": [10.0, 0.0, 0.0], "foot.L": [-4.0, 0.0, 0.0],
    "upperleg01.R": [14.0, 0.0, 2.0], "lowerleg01.R": [22.0, 0.0, 0.0], "foot.R": [-14.0, 0.0, 0.0],
    "upperarm01.L": [14.0, 0.0, -14.0], "lowerarm01.L": [-12.0, 0.0, 0.0],
    "upperarm01.R": [-16.0, 0.0, 14.0], "lowerarm01.R": [-25.0, 0.0, 0.0],
    "spine03": [0.0, -5.0, 0.0], "neck01": [0.0, 4.0, 0.0],
}
# Arms lowered along the body (the shoulders' angle is set per source by
# tune_arms_down), legs together.
ARMS_DOWN_POSE = mirrored({
    "lowerarm01.L": [-8.0, 0.0, 0.0],
    # Legs nearly parallel, feet a few cm apart: a thin body keeps a thigh gap, a heavy
    # one's thighs meet.
    "upperleg01.L": [0.0, 0.0, -8.5],
})


def tune_arms_down(ctx: Context, body: Body, pose: dict) -> dict:
    """Arms lowered from the A-pose, symmetric, until the arm (upper arm, forearm, hand)
    is 1 cm from the hips, belly or thigh: a scan over the shoulder's lowering angle in
    0.5 deg steps with the exact surface distance, keeping the lowest arm that clears
    1 cm (the contact energy's nearest-vertex signs are unreliable in the armpit)."""
    arm = [PARTS.index(p) for p in ("upper_arm_l", "forearm_l", "hand_l")]
    torso = [PARTS.index(p) for p in ("hips", "belly", "thigh_l")]
    best = dict(pose)
    for angle in np.arange(-20.0, -60.0, -0.5):
        trial = dict(pose, **mirrored({"upperarm01.L": [0.0, 0.0, float(angle)]}))
        with torch.no_grad():
            v = pose_body(ctx.model, body, trial).numpy()
        gap = min(pair_measure(v, ctx.faces, ctx.labels, a, t)[0] for a in arm for t in torso)
        if gap < 0.010:
            break
        best = trial
    return best


def rest_direction(ctx: Context, body: Body, bone: str, child: str) -> np.ndarray:
    """(3,) unit rest direction from ``bone``'s head to ``child``'s head."""
    d = ctx.head(body, child) - ctx.head(body, bone)
    return d / np.linalg.norm(d)


def hinge_axis(ctx: Context, body: Body, bone: str, child: str, towards) -> list[float]:
    """Unit axis a of a hinge at ``bone`` such that a positive angle swings the rest
    segment d (bone head -> child head) towards ``towards``: a = d x towards."""
    d = rest_direction(ctx, body, bone, child)
    a = np.cross(d, np.asarray(towards, dtype=float))
    return (a / np.linalg.norm(a)).tolist()


def tune_hands_on_hips(ctx: Context, body: Body, pose: dict, mirror: bool = True,
                       band: tuple[float, float] = (0.0, 0.12)) -> dict:
    """Both palms on the sides of the hips (iliac crest), elbows out, symmetric.

    Start: the upper arm rotated 60 deg about its own axis (internal rotation), so that
    the elbow's flexion swings the forearm down and in (towards the hip) instead of
    forward; elbow flexed 80 deg. Tuned: shoulder (3 dof), elbow (hinge), wrist (3 dof).
    The palm's target is the side of the hips and belly between ``band`` (metres) above
    the hip joints. ``mirror`` False: the left arm only; the right arm keeps its
    rotations in ``pose``."""
    u = rest_direction(ctx, body, "upperarm01.L", "lowerarm01.L")
    elbow = hinge_axis(ctx, body, "lowerarm01.L", "wrist.L", [0.0, 0.0, 1.0])
    # Twisted 60 deg (so the forearm swings down-in and a bit forward) and lowered
    # 15 deg from the A-pose: elbows at waist height.
    joints = [Joint("upperarm01.L", (60.0 * u + [0.0, 0.0, -15.0]).tolist(), mirror=mirror),
              Joint("lowerarm01.L", 80.0, axis=elbow, mirror=mirror),
              Joint("wrist.L", [0.0, 0.0, 0.0], mirror=mirror)]
    hip_y = ctx.head(body, "upperleg01.L")[1]
    side = ctx.facing(body, ("hips", "belly"), [1.0, 0.0, 0.0], 0.5,
                      where=lambda v: (v[:, 1] > hip_y + band[0]) & (v[:, 1] < hip_y + band[1]))
    arm = ctx.part("forearm_l", "hand_l")
    torso = ctx.part("hips", "belly", "chest", "thigh_l")
    goals = [Goal(ctx.palm(body, "L"), side, gap=0.002, k=60)]
    return tune_pose(ctx.model, body, ctx.faces, pose, joints, goals, movers=arm,
                     obstacles=torso, steps=300, lr=1.0)


def free_arm_pose(ctx: Context, body: Body, elevation: float = 60.0, azimuth: float = 45.0,
                  elbow: float = 10.0) -> dict:
    """The right arm raised forward and outward, clear of the body (not tuned).

    The upper arm is swung (shortest rotation, see ``swing``) from its A-pose direction
    to ``elevation`` deg up from hanging straight down, ``azimuth`` deg out from straight
    forward; the elbow is flexed ``elbow`` deg more than its rest bend (anny's rest
    forearm is already bent ~44 deg forward), so the forearm points forward, about
    horizontal. Returns {bone: rotation vector} in degrees, rounded to 0.01."""
    e, a = np.radians(elevation), np.radians(azimuth)
    direction = [-np.sin(e) * np.sin(a), -np.cos(e), np.sin(e) * np.cos(a)]
    shoulder = swing(ctx, body, "upperarm01.R", "lowerarm01.R", direction)
    hinge = elbow * np.asarray(hinge_axis(ctx, body, "lowerarm01.R", "wrist.R", [0.0, 0.0, 1.0]))
    return {"upperarm01.R": [round(float(x), 2) for x in shoulder],
            "lowerarm01.R": [round(float(x), 2) for x in hinge]}


# The palms' target band for the newer hands-on-hips cases, metres above the hip joints:
# 2 cm lower than tune_hands_on_hips' default, which on a heavy body puts the palm on
# the belly, 2 cm above the hips.
LOW_HIP_BAND = (-0.02, 0.10)


def tune_hands_on_hips_low(ctx: Context, body: Body, pose: dict) -> dict:
    """``tune_hands_on_hips`` with the palms aimed at ``LOW_HIP_BAND``."""
    return tune_hands_on_hips(ctx, body, pose, band=LOW_HIP_BAND)


def tune_hand_on_hip_free_arm(ctx: Context, body: Body, pose: dict) -> dict:
    """Left palm on the left hip (``tune_hands_on_hips``, left arm only, ``LOW_HIP_BAND``);
    the right arm raised forward and outward (``free_arm_pose``), kept as it is."""
    return tune_hands_on_hips(ctx, body, {**pose, **free_arm_pose(ctx, body)}, mirror=False,
                              band=LOW_HIP_BAND)


def swing(ctx: Context, body: Body, bone: str, child: str, target) -> np.ndarray:
    """(3,) rotation vector (degrees) turning the rest segment ``bone`` -> ``child`` to
    the direction ``target`` by the shortest rotation."""
    d = rest_direction(ctx, body, bone, child)
    t = np.asarray(target, dtype=float)
    t /= np.linalg.norm(t)
    axis = np.cross(d, t)
    angle = np.degrees(np.arctan2(np.linalg.norm(axis), d @ t))
    return axis / np.linalg.norm(axis) * angle


def tune_hand_on_belly(ctx: Context, body: Body, pose: dict) -> dict:
    """Left palm flat on the front of the belly, beside the navel.

    Start: upper arm twisted in 60 deg and brought down along the body, slightly
    forward; elbow flexed 90 deg so the forearm crosses in front of the belly."""
    u = rest_direction(ctx, body, "upperarm01.L", "lowerarm01.L")
    elbow = hinge_axis(ctx, body, "lowerarm01.L", "wrist.L", [0.0, 0.0, 1.0])
    start = swing(ctx, body, "upperarm01.L", "lowerarm01.L", [0.15, -1.0, 0.25]) + 60.0 * u
    joints = [Joint("upperarm01.L", start.tolist()),
              Joint("lowerarm01.L", 90.0, axis=elbow),
              Joint("wrist.L", [0.0, 0.0, 0.0])]
    navel = ctx.head(body, "spine04")
    front = ctx.facing(body, ("belly",), [0.0, 0.0, 1.0], 0.7,
                       where=lambda v: (np.abs(v[:, 0] - 0.03) < 0.06)
                       & (np.abs(v[:, 1] - navel[1]) < 0.06))
    arm = ctx.part("forearm_l", "hand_l")
    torso = ctx.part("hips", "belly", "chest", "thigh_l", "thigh_r")
    goals = [Goal(ctx.palm(body, "L"), front, gap=0.002, k=60)]
    return tune_pose(ctx.model, body, ctx.faces, pose, joints, goals, movers=arm,
                     obstacles=torso, steps=300, lr=1.0)


def tune_shoulder_rub(ctx: Context, body: Body, pose: dict) -> dict:
    """Left hand on the top-front of the right shoulder, the arm across the chest.

    Start: upper arm swung forward and across (pointing forward-in-down), elbow flexed
    110 deg so the forearm rises towards the opposite shoulder."""
    elbow = hinge_axis(ctx, body, "lowerarm01.L", "wrist.L", [0.0, 0.0, 1.0])
    start = swing(ctx, body, "upperarm01.L", "lowerarm01.L", [-0.25, -0.45, 0.85])
    joints = [Joint("upperarm01.L", start.tolist()),
              Joint("lowerarm01.L", 110.0, axis=elbow),
              Joint("wrist.L", [0.0, 0.0, 0.0])]
    top = ctx.head(body, "upperarm01.R")
    # The front of the shoulder, a little below the joint: a hand rubbing it rests there.
    shoulder = ctx.facing(body, ("upper_arm_r", "chest"), [0.0, 0.35, 0.95], 0.7,
                          where=lambda v: (np.linalg.norm(v - top, axis=1) < 0.08)
                          & (v[:, 1] < top[1]))
    arm = ctx.part("forearm_l", "hand_l")
    torso = ctx.part("belly", "chest", "upper_arm_r", "neck", "head")
    goals = [Goal(ctx.palm(body, "L"), shoulder, gap=0.002, k=25)]
    return tune_pose(ctx.model, body, ctx.faces, pose, joints, goals, movers=arm,
                     obstacles=torso, steps=300, lr=1.0)


def tune_foot_against_leg(ctx: Context, body: Body, pose: dict) -> dict:
    """Left sole against the inner side of the right calf ("tree pose", low).

    Start: left hip flexed 40, abducted 35 and turned out 40 deg, knee flexed 100 deg.
    Tuned: hip (3 dof), knee (hinge), ankle (3 dof)."""
    joints = [Joint("upperleg01.L", [-40.0, 40.0, 35.0]),
              Joint("lowerleg01.L", 100.0, axis=[1.0, 0.0, 0.0]),
              Joint("foot.L", [0.0, 0.0, 0.0])]
    knee = ctx.head(body, "lowerleg01.R")
    ankle = ctx.head(body, "foot.R")
    mid = 0.5 * (knee[1] + ankle[1])
    inner = ctx.facing(body, ("shin_r",), [1.0, 0.0, -0.3], 0.5,
                       where=lambda v: np.abs(v[:, 1] - mid) < 0.07)
    sole = ctx.facing(body, ("foot_l",), [0.0, -1.0, 0.0], 0.7)
    leg = ctx.part("shin_l", "foot_l")
    other = ctx.part("thigh_r", "shin_r", "foot_r")
    goals = [Goal(sole, inner, gap=0.002, k=60)]
    return tune_pose(ctx.model, body, ctx.faces, pose, joints, goals, movers=leg,
                     obstacles=other, steps=300, lr=1.0)


THIN_M = {"gender": 0.1, "age": 0.6, "muscle": 0.4, "weight": 0.0, "height": 0.55, "proportions": 0.5}
BIG_F = {"gender": 0.85, "age": 0.85, "muscle": 0.3, "weight": 1.0, "height": 0.4, "proportions": 0.5}


def case_specs() -> list[CaseSpec]:
    """The example cases, simplest first."""
    return [
        CaseSpec(
            name="step_contact_free",
            description="Walking step, left leg forward, arms slightly away from the body; "
                        "no contact or collision, so the naive transfer is the ground truth.",
            source={"gender": 1.0, "age": 0.667, "muscle": 0.5, "weight": 0.5, "height": 0.5,
                    "proportions": 0.5},
            target={"gender": 0.0, "age": 0.75, "muscle": 0.6, "weight": 0.45, "height": 0.35,
                    "proportions": 0.6},
            pose=STEP_POSE,
            pose_description="mid-stride: left hip flexed 24 deg, right hip extended 14 deg, "
                             "knees 10/22 deg, arms 14 deg below the A-pose swinging opposite "
                             "to the legs, elbows 12/25 deg",
            naive_is_ground_truth=True),
        CaseSpec(
            name="arms_down_thin_to_big",
            description="Arms hanging along the body (about 1 cm from it, not touching) and "
                        "legs together, thin source to a big heavy target: the naive target's "
                        "arms sink into its torso and its thighs into each other.",
            source=THIN_M, target=BIG_F, pose=ARMS_DOWN_POSE,
            pose_description="arms lowered from the A-pose until the arms are 1 cm from "
                             "the hips, belly or thighs (tuned on the source), elbows 8 deg, legs adducted "
                             "8.5 deg",
            tune=tune_arms_down),
        CaseSpec(
            name="arms_down_big_to_thin",
            description="The reverse of arms_down_thin_to_big: the big heavy body's arms hang "
                        "1 cm from its torso; on the thin target they float far from it.",
            source=BIG_F, target=THIN_M, pose=ARMS_DOWN_POSE,
            pose_description="as arms_down_thin_to_big, tuned on the big source",
            # The heavy source's inner thighs touch (a few mm): a real contact to keep.
            intended_contacts=[["thigh_l", "thigh_r"]],
            tune=tune_arms_down),
        CaseSpec(
            name="hands_on_hips_thin_to_big",
            description="Both hands on the hips (palms on the iliac crests, elbows out), thin "
                        "source to a big heavy target: the naive target's hands sink into "
                        "its hips.",
            source={"gender": 0.0, "age": 0.6, "muscle": 0.35, "weight": 0.05, "height": 0.55,
                    "proportions": 0.5},
            target={"gender": 1.0, "age": 0.9, "muscle": 0.3, "weight": 1.0, "height": 0.35,
                    "proportions": 0.5},
            pose=mirrored({"upperleg01.L": [0.0, 0.0, 1.0]}),
            pose_description="upper arms twisted in and elbows flexed (~80 deg at the start), "
                             "palms tuned onto the sides of the hips; symmetric",
            intended_contacts=[["hand_l", "hips"], ["hand_r", "hips"]],
            tune=tune_hands_on_hips),
        CaseSpec(
            name="hands_on_hips_big_to_thin",
            description="Both hands on the hips, heavy muscular man whose inner thighs touch "
                        "already in his rest pose, to a thin woman: the naive target's hands "
                        "float off her narrow hips, and the thigh-thigh contact comes from "
                        "the source's morphology, not the pose (the legs are not posed).",
            source={"gender": 0.0, "age": 0.75, "muscle": 1.0, "weight": 1.0, "height": 0.2,
                    "proportions": 0.5},
            target={"gender": 0.8, "age": 0.6, "muscle": 0.5, "weight": 0.1, "height": 0.5,
                    "proportions": 0.5},
            pose={},
            pose_description="as hands_on_hips_thin_to_big (palms aimed 2 cm lower), tuned "
                             "on the heavy source; legs in the rest pose",
            # The heavy source's inner thighs touch (a few mm) already at rest.
            intended_contacts=[["hand_l", "hips"], ["hand_r", "hips"], ["thigh_l", "thigh_r"]],
            tune=tune_hands_on_hips_low),
        CaseSpec(
            name="hand_on_hip_free_arm",
            description="Left hand on the left hip, the right arm raised forward and outward, "
                        "elbow bent, touching nothing; thin source to a big heavy target: the "
                        "naive target's left hand sinks into its hip, and the free arm must "
                        "keep its pose while the left arm moves.",
            source=THIN_M, target=BIG_F,
            pose=mirrored({"upperleg01.L": [0.0, 0.0, 1.0]}),
            pose_description="left arm as in hands_on_hips_thin_to_big (palm aimed 2 cm "
                             "lower, tuned onto the side of the left hip); right upper arm "
                             "raised 60 deg from hanging, 45 deg out from straight forward, "
                             "elbow bent ~54 deg, forearm pointing forward (not tuned)",
            intended_contacts=[["hand_l", "hips"]],
            tune=tune_hand_on_hip_free_arm),
        CaseSpec(
            name="hand_on_belly",
            description="Left palm on the belly, big round-bellied source to a thin target: "
                        "the naive target's hand floats in front of its flat belly.",
            source={"gender": 0.0, "age": 1.0, "muscle": 0.2, "weight": 1.0, "height": 0.5,
                    "proportions": 0.5},
            target={"gender": 0.8, "age": 0.6, "muscle": 0.5, "weight": 0.1, "height": 0.5,
                    "proportions": 0.5},
            pose={}, pose_description="left arm down and in, elbow ~90 deg, palm tuned onto "
                                      "the belly beside the navel; the rest in the A-pose",
            # The forearm rests on the big belly too (measured ~1 mm).
            intended_contacts=[["hand_l", "belly"], ["forearm_l", "belly"]],
            tune=tune_hand_on_belly),
        *shoulder_rub_cases(),
        CaseSpec(
            name="foot_against_leg",
            description="Standing on the right leg, left sole against the inner right calf; "
                        "athletic source to a heavy target: the naive target's foot sinks "
                        "into its calf.",
            source={"gender": 0.0, "age": 0.7, "muscle": 0.7, "weight": 0.4, "height": 0.6,
                    "proportions": 0.5},
            target={"gender": 1.0, "age": 0.8, "muscle": 0.4, "weight": 0.95, "height": 0.3,
                    "proportions": 0.5},
            pose={}, pose_description="left hip flexed, abducted and turned out, knee "
                                      "flexed ~100 deg, sole tuned onto the inner right "
                                      "calf; arms in the A-pose",
            intended_contacts=[["foot_l", "shin_r"]],
            tune=tune_foot_against_leg),
    ]


def shoulder_rub_cases() -> list[CaseSpec]:
    """One source rubbing its opposite shoulder, three targets of growing size."""
    source = {"gender": 1.0, "age": 0.7, "muscle": 0.5, "weight": 0.5, "height": 0.5,
              "proportions": 0.5}
    targets = {
        "small": ({"gender": 1.0, "age": 0.45, "muscle": 0.3, "weight": 0.2, "height": 0.2,
                   "proportions": 0.5}, "a small slim girl"),
        "medium": ({"gender": 0.3, "age": 0.7, "muscle": 0.6, "weight": 0.7, "height": 0.45,
                    "proportions": 0.5}, "a medium, stockier build"),
        "large": ({"gender": 0.0, "age": 0.75, "muscle": 1.0, "weight": 1.0, "height": 0.3,
                   "proportions": 0.5}, "a large heavy muscular man, not tall: the forearm "
                                        "and hand sink into the chest"),
    }
    return [CaseSpec(
        name=f"shoulder_rub_{size}",
        description=f"Left hand rubbing (touching) the right shoulder, arm across the chest; "
                    f"average woman to {text}.",
        source=source, target=target, pose={},
        pose_description="left upper arm forward and across, elbow ~110 deg, palm tuned "
                         "onto the top-front of the right shoulder",
        intended_contacts=[["hand_l", "upper_arm_r"]],
        tune=tune_shoulder_rub) for size, (target, text) in targets.items()]


README_HEAD = """# Example cases

Generated by `tools/make_examples.py` from the [anny](https://github.com/naver/anny)
parametric body model (MakeHuman-based: 13,718 vertices, 27,420 triangles, 104-bone
rig). Do not edit by hand; regenerate with

```
pip install -e .[fixtures]
python tools/make_examples.py            # all cases (~15 min on a 2-core CPU)
python tools/make_examples.py NAME ...   # some cases; this README is rewritten from
                                         # every case.json present
```

The generator is deterministic (fixed starting angles and step counts, float64, tuned
angles rounded to 0.01 degree). Load a case with `solver.io.cases.load_case(path)`.

## Files of a case folder

- `case.npz` (`np.savez_compressed`): `faces` (27420, 3) int32, shared by all meshes,
  and `source_rest`, `source_pose`, `target_rest`, `target_pose_naive`, each
  (13718, 3) float32, metres, **Y up** (anny's Z-up output mapped by
  (x, y, z) -> (x, z, -y)), +X the character's left, facing +Z, in the model's own
  vertex order. The mesh has 4 connected components: the skin (13,348 vertices), the
  teeth/tongue (226) and two eyes (72 each); all are kept.
  - `source_rest`, `target_rest`: anny's rest (A) pose of each body.
  - `source_pose`: the source body posed; `target_pose_naive`: the target body given
    the *same* joint rotations (naive skeletal transfer).
- `segmentation.json`: `{"parts": [17 names], "labels": [part index per vertex],
  "parents": {part: parent}, "root": "hips"}`, the same for every case.
- `case.json`: name, description, `up` ("y"), `ground` ("auto"),
  `naive_is_ground_truth`, `intended_contacts` (part pairs), `measured_contacts`
  (min surface distance of each intended pair in `source_pose`, metres, 0 when one
  part enters the other), `measured_penetration` (depth of the deepest vertex of one
  part inside the other), `naive_target_contacts` (the same pairs in the naive target),
  `near_pairs_source_pose` / `near_pairs_target_pose_naive` (every non-adjacent part pair
  closer than 2 cm, with distance and penetration), `source` / `target` (anny phenotype
  parameters, rest height, mass estimate = volume x 980 kg/m3), `pose` (a description,
  the rotation of every posed bone and the vertical root offsets).
- `preview.png`: the four meshes, front (top) and from the character's left (bottom),
  coloured by body part.

## How the meshes are made

- **Shape**: anny phenotype parameters, each in 0..1: `gender` (0 male, 1 female),
  `age` (0.333 child, 0.667 young adult ~25 y, 1.0 old ~90 y), `muscle`, `weight`,
  `height`, `proportions`.
- **Placement**: each body is translated vertically so its rest mesh's soles are at
  y = 0. The posed source is then moved vertically so its lowest point is at y = 0
  (the pose lifts or lowers the feet relative to the root); the naive target gets that
  root offset scaled by its hip-height ratio, as skeletal retargeting does. No other
  per-mesh translation: both bodies keep anny's root (pelvis) position in x and z.
- **Pose**: one rotation vector per anny bone, in degrees, about the bone's rest head
  (joint centre), in the rest frame's axes carried along by the parent bone; zero
  rotations give the rest mesh exactly. Skinning is anny's linear blend skinning
  (checked against anny's own forward pass to 1e-6 m). For contact poses a few joint
  angles (shoulder / hip 3 dof, elbow / knee hinge, wrist / ankle 3 dof) are tuned by
  gradient descent: first the contact patch (palm, sole) is aimed at the target region,
  then its nearest vertices are pulled to 2 mm from the surface while a penalty keeps
  the limb out of the body.
- **Segmentation**: per vertex, the part whose anny bones hold the largest sum of its
  skinning weights (summing rather than taking the argmax bone puts the crotch and
  buttocks in the hips), then small disconnected islands of a part go to the
  neighbouring part they touch most, and the eyes and teeth take the part of the
  nearest skin vertex (head). Every part is one edge-connected region of the skin.
  Hierarchy: hips -> belly -> chest -> neck -> head; chest -> upper_arm -> forearm ->
  hand; hips -> thigh -> shin -> foot.
- **Measures**: exact vertex-to-triangle distances (libigl), both ways; "inside" is the
  winding number of the other part closed by fans over its seams.

## Cases
"""


def cm(x: float) -> str:
    """Metres as centimetres, one decimal."""
    return f"{100 * x:.1f} cm"


def write_readme(out_root: Path, head: str = README_HEAD) -> None:
    """``out_root``/README.md: ``head`` (the format and the method), then a table of
    every case present."""
    lines = [head]
    for folder in sorted(p.parent for p in out_root.glob("*/case.json")):
        info = json.loads((folder / "case.json").read_text())
        src, tgt = info["source"], info["target"]
        lines.append(f"### {info['name']}\n\n{info['description']}\n")
        lines.append(f"- pose: {info['pose']['description']}")
        for label, body in (("source", src), ("target", tgt)):
            params = ", ".join(f"{k} {v:g}" for k, v in body["anny_phenotype"].items())
            lines.append(f"- {label}: {params} ({body['height_m']:.2f} m, "
                         f"~{body['mass_kg_estimate']:.0f} kg)")
        lines.append(f"- naive_is_ground_truth: {str(info['naive_is_ground_truth']).lower()}")
        if info["intended_contacts"]:
            for pair, dist in info["measured_contacts"].items():
                pen = info["measured_penetration"][pair]
                naive = info["naive_target_contacts"][pair]
                lines.append(f"- contact {pair}: source distance {cm(dist)}, penetration "
                             f"{cm(pen)}; naive target distance {cm(naive['distance'])}, "
                             f"penetration {cm(naive['penetration'])}")
        else:
            lines.append("- intended contacts: none")
        for key, label in (("near_pairs_source_pose", "source pose"),
                           ("near_pairs_target_pose_naive", "naive target")):
            pairs = info[key]
            text = "; ".join(f"{k} {cm(v['distance'])}" + (f" (pen {cm(v['penetration'])})"
                                                           if v["penetration"] else "")
                             for k, v in pairs.items()) or "none"
            lines.append(f"- non-adjacent parts closer than 2 cm, {label}: {text}")
        lines.append("")
    (out_root / "README.md").write_text("\n".join(lines))


def main(argv=None, specs=case_specs, out: Path = OUT_DIR, readme_head: str = README_HEAD,
         description: str = __doc__) -> None:
    """Build the cases named in ``argv`` (all by default) of the table ``specs()`` into
    ``--out`` (default ``out``), then rewrite its README.md from ``readme_head`` and
    every case.json there. tools/make_heldout.py calls this with its own table."""
    parser = argparse.ArgumentParser(description=description.split("\n")[0])
    parser.add_argument("cases", nargs="*", help="case names (default: all)")
    parser.add_argument("--out", type=Path, default=out)
    args = parser.parse_args(argv)
    table = specs()
    unknown = set(args.cases) - {s.name for s in table}
    if unknown:
        parser.error(f"unknown cases: {', '.join(sorted(unknown))}")
    torch.manual_seed(0)
    model = load_model()
    faces = model.faces.numpy().astype(np.int64)
    template = make_body(model, {})
    seg = segment(model, template.rest.numpy(), faces)
    ctx = Context(model, faces, np.asarray(seg["labels"]))
    err = check_against_anny(model, template, STEP_POSE)
    assert err < 1e-6, f"our skinning differs from anny's by {err} m"
    for spec in [s for s in table if not args.cases or s.name in args.cases]:
        build_case(ctx, spec, seg, args.out)
    write_readme(args.out, readme_head)


if __name__ == "__main__":
    main()
