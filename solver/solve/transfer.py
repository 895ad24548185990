"""The iterative minimisation of paper section 5, for one pose.

All lengths are divided by the character's height before solving and
multiplied back after, so every step, threshold and energy is unit-free and
the result does not depend on whether the meshes are in metres or centimetres.
"""
import time
from dataclasses import dataclass, field
from typing import Callable

import igl
import numpy as np

from solver.io.inputs import TransferInputs
from solver.units import character_height, ground_height, heights, up_vector
from solver.terms.arap import arap_shape, pair_springs
from solver.terms.components import component_bridges
from solver.terms.contact import (KEPT_FACTOR, SUNK_VERTICES, ContactWeights, checked_pairs, contact_residuals,
                                  kept_flags, record_contacts, seam_free_pairs)
from solver.terms.contact_groups import (chosen_groups, group_summaries, held_contacts, held_part_pairs,
                                         surface_retreat)
from solver.errors import InputError, SolveError
from solver.terms.inside import DEPTH_TOLERANCE, find_penetrations, near_pairs, rest_overlaps
from solver.options import TransferOptions
from solver.solve.chebyshev import Chebyshev
from solver.solve.pose import (PoseModel, RotationBounds, apply_pose, free_turn_prior, held_rows, pose_deviation,
                               pose_model, pose_step, prior_metric)
from solver.segmentation import PartGeometry, Segmentation, joints, part_geometry, part_motions
from solver.terms.pieces import place_rigidly, rigid_pieces
from solver.solve.resolve import resolve_penetrations
from solver.rows import squared_norms
from solver.terms.shape import laplacian_shape
from solver.io.validate import check_same_template
from solver.terms.volume import VolumeGap, part_volume_gradients, part_volumes, volume_energy

TERMS = ("shape", "volume", "repulsion", "attraction", "total")
# An energy this small (in character heights squared) counts as zero for the convergence test,
# so that a pose already at its optimum (the identity transfer) stops instead of chasing round-off.
ENERGY_FLOOR = 1e-12
# The last step's clearance beyond a surface a vertex was inside, and the radius of the dent around it,
# in contact thresholds t: just outside (float32 result files keep it outside), a dent ~2 cm wide.
RESOLVE_CLEARANCE, RESOLVE_RADIUS = 0.05, 2.0


@dataclass
class Progress:
    """What the progress callback receives after every iteration."""
    iteration: int
    max_iterations: int
    energies: dict[str, float]
    elapsed: float


@dataclass
class TransferResult:
    """Result of one transfer; ``vertices`` is (n, 3) in the input's units and vertex order."""
    vertices: np.ndarray
    faces: np.ndarray
    energy: dict[str, list[float]]
    iterations: int
    converged: bool
    seconds: float
    timings: dict[str, float]
    contacts: dict[str, int]
    contact_groups: list[dict]
    penetrations: dict[str, int]
    options: TransferOptions
    snapshots: dict[int, np.ndarray] = field(default_factory=dict)
    shape_term: object = None  # the shape term at the end, for the next frame of a sequence (solve_pose's previous)

    def report(self) -> dict:
        """JSON-ready summary: everything but the vertex arrays."""
        return {"iterations": self.iterations, "converged": self.converged, "seconds": self.seconds,
                "timings": self.timings, "energy": self.energy, "contacts": self.contacts,
                "contact_groups": self.contact_groups,
                "penetrations": self.penetrations, "options": self.options.model_dump(),
                "snapshot_iterations": sorted(self.snapshots)}


class _Clock:
    """Accumulates wall time by phase."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    def add(self, phase: str, start: float) -> float:
        now = time.perf_counter()
        self.totals[phase] = self.totals.get(phase, 0.0) + now - start
        return now


@dataclass
class Template:
    """What depends only on the rest shapes and the options, in height units: reused by every pose.

    scale: the character's height (input units per solver unit); ground: the
    ground height in solver units or None; shape: the shape term (its
    factorisation is the costly part of a setup); seam_free: the (part, vertex)
    pairs that may count in any pose (solver.terms.contact.seam_free_pairs);
    target_overlap (k, n): how deep each of them is inside its part in
    target_rest (solver.terms.inside.rest_overlaps), the depth no pose has to undo;
    retreat (n,): how much thinner the target is at each vertex (solver.terms.contact_groups.surface_retreat),
    what tells a pose's girth contacts; pieces: the rigid pieces' vertices (solver.terms.pieces).
    """
    options: TransferOptions
    faces: np.ndarray
    segmentation: Segmentation
    up: np.ndarray
    scale: float
    source_rest: np.ndarray
    target_rest: np.ndarray
    geometry: PartGeometry
    seam_free: np.ndarray
    retreat: np.ndarray
    target_overlap: np.ndarray
    shape: object
    target_volumes: np.ndarray
    rest_volumes: np.ndarray
    model: PoseModel
    weights: ContactWeights
    pieces: tuple
    seconds: float


def prepare_template(source_rest: np.ndarray, target_rest: np.ndarray, faces: np.ndarray, seg: Segmentation,
                     options: TransferOptions | None = None) -> Template:
    """Set up the solve of any pose of this source onto this target (arrays (n, 3), input units)."""
    o = options or TransferOptions()
    tic = time.perf_counter()
    up = up_vector(o.up)
    scale = character_height(source_rest, up)
    if scale <= 0:
        raise InputError("source_rest", "has no extent along the up axis")
    rest, target = source_rest / scale, target_rest / scale
    geo = part_geometry(faces, seg, rest)
    if o.shape_term == "arap":
        shape = arap_shape(rest, target, faces, component_bridges(rest, faces),
                           lambda V: part_volume_gradients(V, geo, seg.n_parts),
                           o.arap_proximal, o.gamma_shape, o.shape_offsets)
    else:
        # No bridges: in the Laplacian offsets they distort the body around the eyes (edge error after
        # 300 steps on step_contact_free: 4.0 % without, 10.6 % two-way, 5.8 % one-way), and the
        # explicit step changes the head so gradually that the eyes keep their place in it (2 mm).
        shape = laplacian_shape(rest, target, faces, o.shape_offsets, o.gamma_shape)
    weights = ContactWeights(o.gamma_contact * o.gamma_repulsion, o.gamma_contact * o.gamma_ground_repulsion,
                             o.gamma_contact * o.gamma_attraction, o.gamma_contact * o.gamma_ground_attraction)
    seam_free = seam_free_pairs(rest, faces, seg, geo, o.seam_margin_ratio)
    return Template(options=o, faces=faces, segmentation=seg, up=up, scale=scale, source_rest=rest,
                    target_rest=target, geometry=geo, seam_free=seam_free,
                    retreat=surface_retreat(rest, target, faces, seg.labels, seg.n_parts, up),
                    target_overlap=rest_overlaps(target, geo, seam_free, o.inside_test), shape=shape,
                    target_volumes=part_volumes(target, geo, seg.n_parts),
                    rest_volumes=part_volumes(rest, geo, seg.n_parts),
                    model=pose_model(seg, o.root_rotation, o.root_translation), weights=weights,
                    pieces=rigid_pieces(faces, len(rest)), seconds=time.perf_counter() - tic)


def transfer(inputs: TransferInputs, options: TransferOptions | None = None,
             progress: Callable[[Progress], None] | None = None, start: np.ndarray | None = None) -> TransferResult:
    """Morph ``source_pose`` into the shape of ``target_rest``, keeping contacts, removing penetrations.

    progress is called after every iteration; an exception it raises stops the
    solve and propagates (that is how callers cancel). start: (n, 3) an earlier
    result of the same inputs (input units) to re-solve from after an edit of
    the options (the contacts held), warm.
    """
    o = options or TransferOptions()
    if inputs.target_rest is None:
        raise InputError("target_rest", "has a mesh of its own: fit the template to it first "
                                        "(solver.registration.target.fit_target)")
    if start is not None:
        check_same_template({"source_pose": (inputs.source_pose, inputs.faces),
                             "start": (np.asarray(start, float), inputs.faces)})
        o = o.model_copy(update={"max_iterations": o.restart_max_iterations,
                                 "min_iterations": min(o.restart_min_iterations, o.restart_max_iterations),
                                 "final_pose_steps": o.restart_final_pose_steps})
    template = prepare_template(inputs.source_rest, inputs.target_rest, inputs.faces, inputs.segmentation, o)
    return solve_pose(template, inputs.source_pose, progress=progress, start=start, setup_seconds=template.seconds)


def pose_transfer_start(template: Template, source_pose: np.ndarray) -> np.ndarray:
    """(n, 3) deformation transfer of source_pose onto the target (input units): the start of a pose
    with no contact, where it carries the target's own rest-pose convention (limb directions)."""
    from solver.solve.deformation_transfer import deformation_transfer
    s = template.scale
    return deformation_transfer(TransferInputs(template.source_rest * s, source_pose,
                                               template.target_rest * s, template.faces, template.segmentation))


def surface_centroid(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(3,) the centroid of the surface (V (n, 3), F (m, 3)): the area-weighted mean of its face centroids, the
    same for any tessellation of one surface (a vertex mean is not: it follows where the vertices are dense)."""
    area = igl.doublearea(V, F)
    return (area[:, None] * V[F].mean(axis=1)).sum(axis=0) / area.sum()


def placement_shift(V: np.ndarray, F: np.ndarray, source_pose: np.ndarray, source_rest: np.ndarray,
                    target_rest: np.ndarray, up: np.ndarray, on_ground: bool) -> np.ndarray:
    """(3,) the translation that puts the result V (n, 3) where source_pose puts the source: its surface
    centroid (surface_centroid) off the source pose's by the target's rest offset from the source's rest,
    along the ground only when ``on_ground`` (the ground holds the heights). All (n, 3), faces F, one unit."""
    shift = (surface_centroid(source_pose, F) + surface_centroid(target_rest, F) - surface_centroid(source_rest, F)
             - surface_centroid(V, F))
    return shift - up * (shift @ up) if on_ground else shift


def largest_motion(V: np.ndarray, before: np.ndarray) -> float:
    """The largest distance a vertex moved from ``before`` to V (both (n, 3))."""
    return float(np.sqrt(np.max(squared_norms(V - before))))


def finite(V: np.ndarray, iteration: int, step: str) -> None:
    """SolveError naming ``iteration`` and ``step`` unless every coordinate of V (n, 3) is finite."""
    if not np.isfinite(V).all():
        bad = int(np.argmax(~np.isfinite(V).all(axis=1)))
        raise SolveError(iteration, step, f"non-finite coordinates (vertex {bad} first)")


def resolve_pose(template: Template, V: np.ndarray, testable: np.ndarray, ground: float | None):
    """The last step of a transfer (solver.solve.resolve) on V (n, 3) in height units, with the pose's testable
    (part, vertex) pairs and ground height (height units or None): (V, the penetrations left). The rigid
    pieces are put back to their shape first (solver.terms.pieces) and stay there: what is inside one moves out."""
    t = template.options.contact_threshold_ratio
    V = place_rigidly(V, template.target_rest, template.pieces)
    fixed = np.zeros(len(V), bool)
    for piece in template.pieces:
        fixed[piece] = True
    return resolve_penetrations(V, template.faces, template.geometry, testable, template.options.inside_test,
                                RESOLVE_CLEARANCE * t, RESOLVE_RADIUS * t, template.up, ground, DEPTH_TOLERANCE,
                                template.target_overlap, fixed)


def pose_contacts(rest: np.ndarray, pose: np.ndarray, faces: np.ndarray, seg: Segmentation, geo: PartGeometry,
                  seam_free: np.ndarray, options: TransferOptions, ground: float | None,
                  retreat: np.ndarray | None = None):
    """(testable (k, n) pairs, every contact recorded on ``pose``, their groups with what ``options`` hold) of
    one pose (n, 3) of the source whose rest shape is ``rest`` (n, 3), both in height units; ``retreat`` (n,):
    the target's (surface_retreat), for its girth contacts (None: no target known)."""
    o = options
    testable = checked_pairs(seam_free, pose, seg, geo, o.inside_test)
    recorded = record_contacts(pose, geo, testable, o.contact_threshold_ratio, up_vector(o.up), ground, seg.labels,
                               o.adjacent_contacts)
    return testable, recorded, chosen_groups(recorded, rest, geo, seg, faces, o.contact_threshold_ratio, o, retreat)


def list_contact_groups(inputs: TransferInputs, options: TransferOptions | None = None,
                        vertex_ids: bool = False) -> list[dict]:
    """The contact groups of ``inputs``' source pose (solver.terms.contact_groups) as a solve records and holds
    them with ``options``, before any solve: JSON-ready, centroids in input units (``vertex_ids``: with each
    group's contact vertices). A target of another topology (target_rest None) is fitted only by the solve:
    without it no group is told a girth contact here."""
    o = options or TransferOptions()
    up = up_vector(o.up)
    scale = character_height(inputs.source_rest, up)
    if scale <= 0:
        raise InputError("source_rest", "has no extent along the up axis")
    rest, pose = inputs.source_rest / scale, inputs.source_pose / scale
    ground = ground_height(inputs.source_pose, up, o.ground)
    seg = inputs.segmentation
    geo = part_geometry(inputs.faces, seg, rest)
    seam_free = seam_free_pairs(rest, inputs.faces, seg, geo, o.seam_margin_ratio)
    retreat = None if inputs.target_rest is None else \
        surface_retreat(rest, inputs.target_rest / scale, inputs.faces, seg.labels, seg.n_parts, up)
    _, recorded, groups = pose_contacts(rest, pose, inputs.faces, seg, geo, seam_free, o,
                                        None if ground is None else ground / scale, retreat)
    return group_summaries(groups, recorded, inputs.source_pose, vertex_ids=vertex_ids)


def solve_pose(template: Template, source_pose: np.ndarray, progress: Callable[[Progress], None] | None = None,
               start: np.ndarray | None = None, pins: tuple[np.ndarray, np.ndarray] | None = None,
               previous: TransferResult | None = None, setup_seconds: float = 0.0) -> TransferResult:
    """The iteration of paper section 5 for one pose (n, 3) of the template's source.

    start: (n, 3) vertices to start from instead of source_pose (a warm start,
    e.g. the previous frame's result carried by the source's motion).
    pins: (vertex indices (p,), positions (p, 3)): ground contacts held where
    the previous frame put them (paper section 6). All in input units.
    previous: the result of the frame before a warm start, whose shape term
    lends this one its state (see the shape term's ``for_pose``).
    """
    o, tp = template.options, template
    t0 = time.perf_counter() - setup_seconds
    clock = _Clock()
    clock.totals["setup"] = setup_seconds
    seg, F, geo, up, scale = tp.segmentation, tp.faces, tp.geometry, tp.up, tp.scale
    ground = ground_height(source_pose, up, o.ground)
    ground = None if ground is None else ground / scale
    pose = source_pose / scale
    t = o.contact_threshold_ratio

    tic = time.perf_counter()
    testable, recorded, groups = pose_contacts(tp.source_rest, pose, F, seg, geo, tp.seam_free, o, ground, tp.retreat)
    contacts = held_contacts(recorded, groups)
    if pins is not None:
        contacts = contacts.pin(np.asarray(pins[0], np.int64), np.asarray(pins[1], float) / scale, o.pin_slack * t)
    model, weights = tp.model, tp.weights
    earlier = None if previous is None else previous.shape_term
    if o.shape_term == "arap" and o.shape_contacts and len(contacts.pairs):
        # The pairs' attraction, weighted as in the total energy against the shape's, beyond what counts as
        # kept (KEPT_FACTOR t) only: within it the rigid pose step alone places the hand, as in the paper (with
        # the threshold t itself the hand bends onto what it touches: edge error +0.1-0.2 points on hands on hips).
        springs = pair_springs(tp.shape.data, contacts.pairs[:, 0], contacts.faces, contacts.bary,
                               weights.attraction / max(o.gamma_shape, 1e-300), KEPT_FACTOR * t)
        shape = tp.shape.for_pose(pose, earlier, springs)
    else:
        shape = tp.shape.for_pose(pose, earlier)
    target_volumes = tp.target_volumes
    if o.volume_targets == "delta":
        # the pose's own volume change (skin compressed at a bent joint) carries over to the target
        target_volumes = target_volumes * part_volumes(pose, geo, seg.n_parts) / tp.rest_volumes
    tic = clock.add("setup", tic)

    # Only a cold solve is extrapolated: a warm one starts near its answer, in a few iterations.
    chebyshev = Chebyshev(o.chebyshev_rho, o.chebyshev_start) if o.chebyshev_rho > 0 and start is None and \
        previous is None else None
    if start is None and (o.start == "deformation_transfer" or (o.start == "auto" and len(contacts.pairs) == 0)):
        start = pose_transfer_start(tp, source_pose)
        tic = clock.add("setup", tic)
    V = pose.copy() if start is None else np.asarray(start, float) / scale
    aux = shape.prepare(V)
    # Between two refreshes only the pairs near a part are tested (solver.terms.inside.near_pairs), and of those
    # only the ones that may have crossed their part's surface (NearPairs.penetrations); a refresh is due after
    # inside_refresh iterations, or once a vertex has moved half the margin less the common shift: two parts
    # then came at most a margin closer. A cold start's first steps move that far; a warm-started frame's rarely do.
    margin = o.inside_margin_ratio
    near = None if o.inside_refresh == 1 else near_pairs(V, geo, testable, margin, o.inside_test)
    since = 0

    def penetrations(V):
        """The penetrations at V: of every testable pair, or of the near ones since the last search."""
        if near is None:
            return find_penetrations(V, geo, testable, o.inside_test, tp.target_overlap)
        return near.penetrations(V, geo, o.inside_test, tp.target_overlap)

    pens = penetrations(V)
    res = contact_residuals(V, pens, contacts, t, up, ground, weights)
    history = {k: [] for k in TERMS}
    snapshots = {0: V * scale} if 0 in o.snapshot_iterations else {}

    def record(V, aux, res) -> tuple[dict[str, float], np.ndarray]:
        """Energies at V (appended to the history), and the part volumes the next step reuses."""
        volumes = part_volumes(V, geo, seg.n_parts)
        e_shape = shape.energy(V, aux)
        e_vol = o.gamma_volume * volume_energy(volumes, target_volumes)
        e_rep, e_att = res.energies(V)
        e = {"shape": e_shape, "volume": e_vol, "repulsion": e_rep, "attraction": e_att,
             "total": e_shape + e_vol + e_rep + e_att}
        for k, v in e.items():
            history[k].append(v)
        return e, volumes

    _, volumes = record(V, aux, res)
    tic = clock.add("energy", tic)
    converged, calm, iteration = False, 0, 0
    bounds = RotationBounds(len(model.rotating), o.pose_max_angle, o.pose_adaptive_bounds)

    # Least change: every joint is pulled back to its turn in source_pose, as dear as the body it moves that
    # no contact asked to move (solver.solve.pose.prior_metric), and a chain's own turns as far as they move
    # none of its contacts (free_turn_prior). The chains join the parts of the held contacts
    # and, from the iteration they first do, any two parts not adjacent that sink into each other.
    turns, _ = part_motions(tp.source_rest, pose, seg.labels, seg.n_parts)
    chain_pairs = {tuple(p) for p in held_part_pairs(groups, recorded, seg.labels).tolist()}

    def prior(V, c, pens, res) -> tuple[np.ndarray | None, np.ndarray | None]:
        if o.pose_prior == 0 or o.pose_step != "gauss-newton":
            return None, None
        sunk, count = np.unique(np.column_stack([seg.labels[pens.vertex], pens.part]), axis=0, return_counts=True)
        # Not two adjacent parts: their chain would be the joint between them, freed by a fold of that joint
        # or by skin crossing the fan that closes a part (the mouth's inside past the neck's cap as a short
        # body's neck is grown, which turned the head 19° on heldout_shoulder_rub_short_to_tall).
        deep = (count >= SUNK_VERTICES) & ~geo.adjacency[sunk[:, 0], sunk[:, 1]]
        chain_pairs.update(tuple(p) for p in sunk[deep].tolist())
        chain = seg.chains(np.array(sorted(chain_pairs), np.int64).reshape(-1, 2))
        carried = ~chain & (seg.parent >= 0) & chain[np.maximum(seg.parent, 0)]
        P = prior_metric(V, seg.labels, c, model, chain, o.pose_prior, o.pose_prior_contact_joints)
        if o.pose_free_turns > 0:
            P += free_turn_prior(V, seg.labels, c, model, chain, held_rows(contacts, res), o.pose_prior,
                                 o.pose_free_turns)
        return pose_deviation(V, tp.target_rest, turns, seg.labels, model, carried), P
    older = None  # the iterate before V_before, what an accelerated iterate is extrapolated from
    for iteration in range(1, o.max_iterations + 1):
        V_before = V
        # 1. vertex steps on shape and volume, each with the frames (or rotations) of the current mesh
        for sub in range(o.vertex_substeps):
            if sub:
                aux = shape.prepare(V)
                volumes = part_volumes(V, geo, seg.n_parts)
            gap = VolumeGap(volumes, target_volumes, V, geo, seg.labels, o.gamma_volume)
            V = shape.step(V, aux, o.epsilon, gap)
        finite(V, iteration, "the shape step (shape and volume terms)")
        if tp.pieces:  # rigid pieces back to their shape: what presses on one yields, not the piece
            V = place_rigidly(V, tp.target_rest, tp.pieces)
        tic = clock.add("vertex_step", tic)
        # 2. one step on the rigid pose of the part tree for the contact energy
        since += 1
        if near is not None and (since >= o.inside_refresh or near.moved(V).max() > margin / 2):
            near, since = near_pairs(V, geo, testable, margin, o.inside_test), 0
        pens = penetrations(V)
        tic = clock.add("inside_test", tic)
        res = contact_residuals(V, pens, contacts, t, up, ground, weights)
        c = joints(V, seg, geo)
        try:
            delta = pose_step(res, V, seg.labels, c, model, o.pose_step, o.pose_learning_rate, o.pose_damping,
                              bounds, o.pose_max_shift, *prior(V, c, pens, res), o.pose_translation_damping)
        except np.linalg.LinAlgError as exc:  # what a non-finite residual or prior makes of its eigenproblems
            raise SolveError(iteration, "the pose step (contact and prior terms)", f"no solution ({exc})") from None
        V = apply_pose(V, delta, c, model)
        finite(V, iteration, "the pose step (contact and prior terms)")
        # the motion test reads the step itself, Φ(x_k) − x_k (the iteration's residual), not the extrapolation
        moved = largest_motion(V, V_before)
        if chebyshev is not None:
            V, older = chebyshev.extrapolate(iteration, V, older), V_before
        tic = clock.add("pose_step", tic)
        # 3. frames of the new mesh, for the energy now and the next vertex step
        aux = shape.prepare(V)
        e, volumes = record(V, aux, res)
        bad = [k for k, v in e.items() if not np.isfinite(v)]
        if bad:
            raise SolveError(iteration, f"the {bad[0]} energy", f"{e[bad[0]]}")
        tic = clock.add("energy", tic)
        if iteration in o.snapshot_iterations:
            snapshots[iteration] = V * scale
        if progress is not None:
            progress(Progress(iteration, o.max_iterations, e, time.perf_counter() - t0))
        # Calm: the energy has stopped changing, or the mesh has stopped moving (ARAP keeps lowering its
        # energy by ~1 %/iteration long after no vertex moves by a visible amount).
        still = moved <= o.motion_tolerance_ratio
        before = history["total"][-2]
        if chebyshev is not None and e["total"] > before:
            chebyshev.restart()
        steady = abs(before - e["total"]) <= o.tolerance * max(before, ENERGY_FLOOR)
        calm = calm + 1 if still or steady else 0
        if iteration >= o.min_iterations and calm >= o.patience:
            converged = True
            break

    # A few pose steps with the shape held: the last vertex step's small penetrations are left to them
    # rather than to a next iteration that would reshape again.
    for _ in range(o.final_pose_steps):
        pens = penetrations(V)
        res = contact_residuals(V, pens, contacts, t, up, ground, weights)
        c = joints(V, seg, geo)
        V = apply_pose(V, pose_step(res, V, seg.labels, c, model, o.pose_step, o.pose_learning_rate,
                                    o.pose_damping, bounds, o.pose_max_shift, *prior(V, c, pens, res),
                                    o.pose_translation_damping), c, model)
    tic = clock.add("pose_step", tic)
    if pins is None and previous is None:
        # Nothing in the energy holds the body along the ground (the contacts between parts, the shape and
        # the volume move with it, the ground holds heights only), and the pose steps let it drift there: on
        # hands_on_hips_thin_to_big the hips went 27 mm back in 30 iterations, 44 mm in 120, and a target
        # of another topology drifted at another rate. The result is placed instead, by its surface: the
        # same for any mesh of the same body. A sequence's warm frames follow their pins and the frame before.
        V = V + placement_shift(V, F, pose, tp.source_rest, tp.target_rest, up, ground is not None)
    if o.resolve_penetrations:
        V, final_pens = resolve_pose(tp, V, testable, ground)
        tic = clock.add("resolve", tic)
    else:
        final_pens = find_penetrations(V, geo, testable, o.inside_test, tp.target_overlap).deeper_than(DEPTH_TOLERANCE)
    final_res = contact_residuals(V, final_pens, contacts, t, up, ground, weights)
    kept_pairs = int(len(contacts.pairs) - np.count_nonzero(final_res.kind == 2))
    below = 0 if ground is None else int(np.count_nonzero(heights(V, up) < ground - DEPTH_TOLERANCE))
    clock.add("energy", tic)
    return TransferResult(
        vertices=V * scale, faces=F, energy=history, iterations=iteration, converged=converged,
        seconds=time.perf_counter() - t0, timings=clock.totals,
        contacts={"pairs": int(len(contacts.pairs)), "pairs_within_t": kept_pairs,
                  "ground": int(len(contacts.ground)),
                  "ground_within_t": int(len(contacts.ground) - np.count_nonzero(final_res.kind == 3)),
                  "pinned": int(len(contacts.pinned)),
                  "pinned_held": int(len(contacts.pinned) - np.count_nonzero(final_res.kind == 4))},
        contact_groups=group_summaries(groups, recorded, source_pose,
                                       *kept_flags(V, recorded, KEPT_FACTOR * t, up, ground)),
        penetrations={"vertices_inside_other_parts": int(len(np.unique(final_pens.vertex))),
                      "below_ground": below},
        options=o, snapshots=snapshots, shape_term=shape)
