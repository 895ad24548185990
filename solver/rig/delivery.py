"""The solved frames delivered on the target's own skeleton: its joints fitted (solver.rig.joint_fit), what
skinning leaves corrected (solver.rig.correctives), and the frames a viewer will show, measured.

``skeletal_result(skinned, frames, tolerance)`` fits a skinned target (solver.io.skinned_mesh.SkinnedMesh) to the
solved frames on its welded vertices and gives the delivered frames with the residual per frame.
``on_template(...)`` takes what delivery changed back onto the template, where the quality measures run, so
that the report measures the frames as delivered.
"""
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from solver.registration.carry import carry_map
from solver.rig.correctives import Correctives, blended_skinning, corrective_shapes, skinned_points
from solver.rig.joint_fit import JointFit, fit_joints

MM = 1000.0  # glTF's unit is the metre


@dataclass
class SkeletalResult:
    """A clip on the target's skeleton and what a viewer will show of it."""
    joints: JointFit
    correctives: Correctives
    frames: np.ndarray          # (F, n, 3) delivered: the skeleton's skinning with the correctives, welded
    residual: list[dict]        # per frame: skeletal and delivered distance to the solved frame (mm), corrected
    seconds: dict               # the joint fit's and the correctives'

    def report(self) -> dict:
        """JSON-ready: joints animated, corrective shapes, the residuals' summary and per frame, the time."""
        worst = {k: max(r[k] for r in self.residual) for k in ("skeletal_max_mm", "delivered_max_mm")}
        means = {k: float(np.mean([r[k] for r in self.residual])) for k in ("skeletal_mean_mm", "delivered_mean_mm")}
        frames = max(len(self.residual), 1)
        return {"joints": int(len(self.joints.moved)), "joints_fitted": int(self.joints.moved.sum()),
                "correctives": self.correctives.count, "corrective_vertices": int(len(self.correctives.vertices)),
                **means, **worst, "fit_ms_per_frame": 1000 * self.seconds["joints"] / frames,
                "seconds": self.seconds, "per_frame": self.residual}


# surfaces that came closer than the contact radius are held only where they were this many radii apart at rest
# (nearer at rest, they are one surface's neighbours)
APART = 3.0
# a vertex near the ground that moves less than this many radii sideways from one frame to the next is planted
STILL = 0.01


@dataclass
class Holds:
    """Where the solved frames touch something, in the frames' units: the ground's height along ``up`` (None: no
    ground) and the radius within which a vertex touches the ground or another surface."""
    up: np.ndarray
    ground: float | None
    radius: float


def solve_holds(options, ground: float | None, rest: np.ndarray) -> Holds:
    """The Holds of a solve under TransferOptions ``options`` with the ground at ``ground`` (None: none) on a
    character at ``rest`` (n, 3): the radius within which the quality measures count a contact as kept."""
    from solver.units import character_height, up_vector
    from solver.terms.contact import KEPT_FACTOR
    up = up_vector(options.up)
    return Holds(up, ground, KEPT_FACTOR * options.contact_threshold_ratio * character_height(rest, up))


# what the solve made exact is delivered within these shares of the corrective tolerance: a vertex touching
# another surface (a tenth of a millimetre more would be inside it), and a planted one (a foot the solve locked:
# a tenth of a millimetre is no slide the eye or the measures see, and soles are a thousand vertices a frame)
TOUCHING_SHARE = 0.01
PLANTED_SHARE = 0.1


def held_shares(frames: np.ndarray, rest: np.ndarray, holds: Holds) -> np.ndarray:
    """(F, n) each vertex-frame's bound as a share of the corrective tolerance: TOUCHING_SHARE for the vertices of
    ``frames`` (F, n, 3) within ``holds.radius`` of a vertex that lay more than APART radii from them in ``rest``
    (n, 3) (a hand on a hip, an arm on a belly, thighs together), PLANTED_SHARE for those within the radius of
    the ground and still (under STILL radii sideways) from this frame to the next or from the one before, else
    1."""
    shares = np.ones(frames.shape[:2])
    if holds.ground is not None:
        low = frames @ holds.up - holds.ground < holds.radius
        step = np.diff(frames, axis=0)
        step -= (step @ holds.up)[..., None] * holds.up
        planted = low[1:] & low[:-1] & (np.linalg.norm(step, axis=2) < STILL * holds.radius)
        shares[1:][planted] = PLANTED_SHARE
        shares[:-1][planted] = PLANTED_SHARE
    rest32 = rest.astype(np.float32)  # (half a million pairs a frame on a 15k-vertex body: their rest gaps in
    for f, X in enumerate(frames):    # single precision, squared, take half the time)
        pairs = cKDTree(X).query_pairs(holds.radius, output_type="ndarray")
        if len(pairs):
            gap = rest32[pairs[:, 0]] - rest32[pairs[:, 1]]
            apart = np.einsum("ij,ij->i", gap, gap) > (APART * holds.radius) ** 2
            shares[f, pairs[apart].ravel()] = TOUCHING_SHARE
    return shares


# a vertex with at least this weight on one joint is bound to it alone
ONE_JOINT = 1.0 - 1e-6
# a rigid piece's vertices count this many times a flesh vertex in its joint's fit: the solve kept the piece
# rigid, so its bone can carry it exactly, and the flesh around it takes the correctives instead
RIGID_EMPHASIS = 100.0


def rigid_pieces(skinned) -> np.ndarray:
    """(n,) the piece (connected component) of each vertex of ``skinned`` where the piece is bound whole to one
    joint (an armour plate, an eye: skinning moves it rigidly, and a corrective must not bend it), else -1."""
    from scipy.sparse.csgraph import connected_components
    from solver.mesh import vertex_adjacency
    W = skinned.weights.tocsr()
    joint = np.asarray(W.argmax(axis=1)).ravel()
    single = W.max(axis=1).toarray().ravel() >= ONE_JOINT
    _, piece = connected_components(vertex_adjacency(skinned.faces, len(skinned.rest)), directed=False)
    first = np.full(piece.max() + 1, -1)
    first[piece[::-1]] = joint[::-1]          # one joint of each piece
    whole = np.ones(piece.max() + 1, bool)
    np.logical_and.at(whole, piece, single & (joint == first[piece]))
    return np.where(whole[piece], piece, -1)


def skeletal_result(skinned, frames: np.ndarray, tolerance: float, holds: Holds | None = None) -> SkeletalResult:
    """The SkeletalResult of ``skinned`` (a SkinnedMesh, welded) fitted to ``frames`` (F, n, 3) on its welded
    vertices, the correctives within ``tolerance`` (metres), and the vertices that touch something under
    ``holds`` within a share of it (held_shares)."""
    from solver.io.skinning import skinning_matrices
    frames = np.asarray(frames, np.float64)
    pieces = rigid_pieces(skinned)
    joints = fit_joints(skinned, frames, np.where(pieces >= 0, RIGID_EMPHASIS, 1.0))
    tic = time.perf_counter()
    blended = blended_skinning(skinned.weights, skinning_matrices(skinned, joints.trs))
    plain = skinned_points(blended, skinned.bind)
    shares = None if holds is None else held_shares(frames, skinned.rest, holds)
    floor = None if holds is None or holds.ground is None else (holds.up, holds.ground, holds.radius)
    regions = np.asarray(skinned.weights.tocsr().argmax(axis=1)).ravel()  # each vertex's joint that carries it most
    correctives = corrective_shapes(blended, skinned.bind, frames, tolerance, regions, shares, pieces, floor)
    offsets = correctives.offsets(len(skinned.bind))
    delivered = skinned_points(blended, skinned.bind + offsets)
    seconds = {"joints": joints.seconds, "correctives": time.perf_counter() - tic}
    before = np.linalg.norm(plain - frames, axis=2) * MM
    after = np.linalg.norm(delivered - frames, axis=2) * MM
    moved = np.abs(offsets).max(axis=2) > 0
    residual = [{"frame": k, "skeletal_mean_mm": float(before[k].mean()), "skeletal_max_mm": float(before[k].max()),
                 "delivered_mean_mm": float(after[k].mean()), "delivered_max_mm": float(after[k].max()),
                 "corrected_vertices": int(moved[k].sum()),
                 "held_vertices": 0 if shares is None else int((shares[k] < 1).sum())}
                for k in range(len(frames))]
    return SkeletalResult(joints, correctives, delivered, residual, seconds)


def on_template(template_frames: np.ndarray, solved: np.ndarray, delivered: np.ndarray, target_rest: np.ndarray,
                target_faces: np.ndarray, template_rest: np.ndarray) -> np.ndarray:
    """(F, n, 3) the template's frames ``template_frames`` moved by what delivery changed on the target's own
    mesh (``delivered`` - ``solved``, (F, k, 3) on the target's (k, 3) ``target_rest`` with ``target_faces``),
    taken at each template vertex's closest point on the target at rest (``template_rest`` (n, 3), the
    template fitted to it): the quality measures then measure the frames as delivered."""
    where = carry_map(target_rest, target_faces, template_rest)
    corners = target_faces[where.face]                       # (n, 3)
    change = delivered - solved
    return template_frames + np.einsum("nc,fncd->fnd", where.bary, change[:, corners])


@dataclass
class RigTarget:
    """The skeleton a result goes onto and the file it is written into."""
    skinned: object     # solver.io.skinned_mesh.SkinnedMesh
    data: bytes         # the target's own glTF, or its mesh rigged with the source's skeleton (carried_rig)
    name: str
    carried: bool       # the rig is the source's, carried onto a target that had none


def target_rig(data: bytes, name: str, rig_out: str, limits=None, carry=None) -> RigTarget | None:
    """The RigTarget of the target file ``data`` (``name``) under ``rig_out``: 'vertex' none; a skinned glTF its
    own skeleton; else, for 'skeletal', the GLB ``carry()`` makes (the source's skeleton carried onto it:
    solver.rig.carried_rig), or InputError naming ``name`` where there is none to carry; 'auto' none."""
    from solver.errors import InputError
    from solver.io.gltf_scene import choose_character, open_gltf
    from solver.limits import DEFAULT_LIMITS
    from solver.io.skinning import read_skinned
    limits = limits or DEFAULT_LIMITS
    if rig_out == "vertex":
        return None
    if name.lower().endswith((".glb", ".gltf")) and choose_character(open_gltf(data, name, limits)).skin is not None:
        return RigTarget(read_skinned(data, name, limits), data, name, False)
    if rig_out == "auto":
        return None
    if carry is None:
        raise InputError(name, "has no skin: rig_out 'skeletal' needs a skinned glTF/GLB target, or a skinned "
                               "source whose skeleton it carries onto it ('auto' writes this one's result as "
                               "vertex animation)")
    rigged, stem = carry(), name.rsplit(".", 1)[0] + ".glb"
    return RigTarget(read_skinned(rigged, stem, limits), rigged, stem, True)


@dataclass
class Delivery:
    """What is delivered of a clip on a skinned target: the fit, and its frames on the target's own vertices
    and on the template (where the quality is measured)."""
    skinned: object               # the target (solver.io.skinned_mesh.SkinnedMesh)
    skeletal: SkeletalResult
    file_frames: np.ndarray       # (F, k, 3) the target's own vertices (its seam copies included)
    template_frames: np.ndarray   # (F, n, 3)


def deliver(skinned, template_frames: np.ndarray, solved: np.ndarray, target_faces: np.ndarray,
            template_rest: np.ndarray | None, tolerance: float, holds: Holds | None = None) -> Delivery:
    """The Delivery of the solved clip ``template_frames`` (F, n, 3), carried onto the target's own vertices as
    ``solved`` (F, k, 3), on ``skinned``'s skeleton with correctives within ``tolerance`` (metres), the vertices
    touching something (``holds``) kept where the solve put them.
    ``template_rest``: the template fitted to the target (None when the target is the template's own mesh)."""
    result = skeletal_result(skinned, skinned.weld.welded(solved), tolerance, holds)
    file_frames = skinned.weld.unwelded(result.frames)
    if template_rest is None:
        return Delivery(skinned, result, file_frames, file_frames)
    target_rest = skinned.weld.unwelded(skinned.rest)
    return Delivery(skinned, result, file_frames, on_template(template_frames, solved, file_frames, target_rest, target_faces,
                                                     template_rest))


def skeletal_file(fmt: str, data: bytes, name: str, delivery: Delivery, fps: float, visual=None,
                  limits=None) -> bytes:
    """The result file of a skeletal ``delivery`` at ``fps``: 'glb' the target's own file ``data`` (``name``) with
    the clip (solver.rig.skeletal_glb), 'usdc' UsdSkel (solver.rig.skeletal_usd; ``visual``'s UVs where they are
    the file's vertices')."""
    from solver.limits import DEFAULT_LIMITS
    if fmt == "glb":
        from solver.rig.skeletal_glb import skeletal_glb
        return skeletal_glb(data, name, delivery.skinned, delivery.skeletal, fps, limits or DEFAULT_LIMITS)
    from solver.io.sequences import visual_uvs
    from solver.rig.skeletal_usd import skeletal_usd
    uvs = visual_uvs(visual)
    return skeletal_usd(delivery.skinned, delivery.skeletal, fps,
                        uvs if uvs is not None and len(uvs) == len(delivery.skinned.weld.of) else None)
