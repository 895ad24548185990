"""The iterative minimisation of paper section 5, for one pose.

All lengths are divided by the character's height before solving and
multiplied back after, so every step, threshold and energy is unit-free and
the result does not depend on whether the meshes are in metres or centimetres.
solve_pose: the pose's set-up (solver.solve.iteration.pose_terms, its start), the iteration
(solver.solve.iteration.PoseIteration), its final pose steps, the placement, the last step (resolve_pose)
and the result (pose_result); what every pose shares is set up once (solver.solve.template).
"""
from dataclasses import dataclass, field
from typing import Callable

import igl
import numpy as np

from solver.errors import InputError
from solver.io.transfer_inputs import TransferInputs
from solver.io.validate import check_same_template
from solver.options import TransferOptions
from solver.solve.iteration import (Clock, PoseIteration, PoseTerms, pose_terms, pose_transfer_start,
                                    starts_from_transfer)
from solver.solve.resolve import ResolveOptions, resolve_penetrations
from solver.solve.template import Template, pose_ground, prepare_template, rest_contacts
from solver.terms.contact import KEPT_FACTOR, kept_flags
from solver.terms.contact_groups import group_summaries
from solver.terms.contact_setup import contact_setup
from solver.terms.inside import DEPTH_TOLERANCE, Penetrations, find_penetrations
from solver.terms.pieces import place_rigidly
from solver.units import heights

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


def resolve_pose(template: Template, V: np.ndarray, testable: np.ndarray, ground: float | None):
    """The last step of a transfer (solver.solve.resolve) on V (n, 3) in height units, with the pose's testable
    (part, vertex) pairs and ground height (height units or None): (V, the penetrations left). The rigid
    pieces are put back to their shape first (solver.terms.pieces) and stay there: what is inside one moves out."""
    t = template.options.contact_threshold_ratio
    V = place_rigidly(V, template.target_rest, template.pieces)
    fixed = np.zeros(len(V), bool)
    for piece in template.pieces:
        fixed[piece] = True
    settings = ResolveOptions(template.options.inside_test, RESOLVE_CLEARANCE * t, RESOLVE_RADIUS * t, template.up,
                              ground, DEPTH_TOLERANCE)
    return resolve_penetrations(V, template.faces, template.geometry, testable, settings, template.target_overlap,
                                fixed)


def list_contact_groups(inputs: TransferInputs, options: TransferOptions | None = None,
                        vertex_ids: bool = False) -> list[dict]:
    """The contact groups of ``inputs``' source pose (solver.terms.contact_groups) as a solve records and holds
    them with ``options``, before any solve: JSON-ready, centroids in input units (``vertex_ids``: with each
    group's contact vertices). A target of another topology (target_rest None) is fitted only by the solve:
    without it no group is told a girth contact here."""
    o = options or TransferOptions()
    seg, pose = inputs.segmentation, inputs.source_pose
    rest = rest_contacts(inputs.source_rest, inputs.target_rest, inputs.faces, seg, o)
    _, recorded, groups = contact_setup(rest.rest, pose / rest.scale, inputs.faces, seg, rest.geometry, rest.seam_free,
                                        o, pose_ground(pose, rest.up, rest.scale, o.ground), rest.retreat)
    return group_summaries(groups, recorded, pose, vertex_ids=vertex_ids)


def placed(template: Template, terms: PoseTerms, V: np.ndarray) -> np.ndarray:
    """V (n, 3, height units) moved where the source pose puts the source (placement_shift)."""
    # Nothing in the energy holds the body along the ground (the contacts between parts, the shape and
    # the volume move with it, the ground holds heights only), and the pose steps let it drift there: on
    # hands_on_hips_thin_to_big the hips went 27 mm back in 30 iterations, 44 mm in 120, and a target
    # of another topology drifted at another rate. The result is placed instead, by its surface: the
    # same for any mesh of the same body. A sequence's warm frames follow their pins and the frame before.
    tp = template
    return V + placement_shift(V, tp.faces, terms.pose, tp.source_rest, tp.target_rest, tp.up,
                               terms.ground is not None)


def final_penetrations(template: Template, terms: PoseTerms, V: np.ndarray) -> tuple[np.ndarray, Penetrations]:
    """V (n, 3, height units) after the last step where the options resolve penetrations, and the penetrations
    deeper than DEPTH_TOLERANCE left at it."""
    tp, testable = template, terms.contacts.testable
    if tp.options.resolve_penetrations:
        return resolve_pose(tp, V, testable, terms.ground)
    return V, find_penetrations(V, tp.geometry, testable, tp.options.inside_test,
                                tp.target_overlap).deeper_than(DEPTH_TOLERANCE)


def pose_result(it: PoseIteration, V: np.ndarray, pens: Penetrations, source_pose: np.ndarray,
                clock: Clock) -> TransferResult:
    """The TransferResult of the solved V (n, 3, height units) of source_pose (n, 3, input units), with the
    penetrations ``pens`` left at it: what its contacts kept, in input units."""
    tp, terms, o = it.template, it.terms, it.options
    t, up, ground, held = o.contact_threshold_ratio, tp.up, terms.ground, terms.held
    res = it.residuals(V, pens)
    below = 0 if ground is None else int(np.count_nonzero(heights(V, up) < ground - DEPTH_TOLERANCE))
    clock.lap("energy")
    return TransferResult(
        vertices=V * tp.scale, faces=tp.faces, energy=it.history, iterations=it.iteration, converged=it.converged,
        seconds=clock.elapsed(), timings=clock.totals,
        contacts={"pairs": int(len(held.pairs)),
                  "pairs_within_t": int(len(held.pairs) - np.count_nonzero(res.kind == 2)),
                  "ground": int(len(held.ground)),
                  "ground_within_t": int(len(held.ground) - np.count_nonzero(res.kind == 3)),
                  "pinned": int(len(held.pinned)),
                  "pinned_held": int(len(held.pinned) - np.count_nonzero(res.kind == 4))},
        contact_groups=group_summaries(terms.contacts.groups, terms.contacts.recorded, source_pose,
                                       *kept_flags(V, terms.contacts.recorded, KEPT_FACTOR * t, up, ground)),
        penetrations={"vertices_inside_other_parts": int(len(np.unique(pens.vertex))), "below_ground": below},
        options=o, snapshots=it.snapshots, shape_term=terms.shape)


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
    clock = Clock(setup_seconds)
    terms = pose_terms(tp, source_pose, pins, None if previous is None else previous.shape_term)
    clock.lap("setup")
    cold = start is None and previous is None
    if starts_from_transfer(tp, terms, start):
        start = pose_transfer_start(tp, source_pose)
        clock.lap("setup")
    it = PoseIteration(tp, terms, terms.pose.copy() if start is None else np.asarray(start, float) / tp.scale, cold)
    clock.lap("energy")
    it.run(clock, None if progress is None else
           lambda iteration, e: progress(Progress(iteration, o.max_iterations, e, clock.elapsed())))
    V = it.final_pose_steps()
    clock.lap("pose_step")
    if pins is None and previous is None:
        V = placed(tp, terms, V)
    V, pens = final_penetrations(tp, terms, V)
    if o.resolve_penetrations:
        clock.lap("resolve")
    return pose_result(it, V, pens, source_pose, clock)
