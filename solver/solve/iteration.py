"""One pose's iteration (paper section 5), in height units: the terms set up for the pose, where it starts, and
the state an iteration carries to the next (PoseIteration: a vertex step on shape and volume, a rigid pose step on
the contacts, the energies).
"""
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from solver.errors import SolveError
from solver.io.transfer_inputs import TransferInputs
from solver.rows import squared_norms
from solver.segmentation import joints, part_motions
from solver.solve.chebyshev import Chebyshev
from solver.solve.pose import (PosePrior, PoseStepOptions, RotationBounds, apply_pose, free_turn_prior, held_rows,
                               pose_deviation, pose_step, prior_metric)
from solver.solve.template import Template, pose_ground
from solver.terms.arap import pair_springs
from solver.terms.contact import KEPT_FACTOR, SUNK_VERTICES, Residuals, SourceContacts, contact_residuals
from solver.terms.contact_groups import held_part_pairs
from solver.terms.contact_setup import ContactSetup, contact_setup
from solver.terms.inside import Penetrations, find_penetrations, near_pairs
from solver.terms.pieces import place_rigidly
from solver.terms.volume import VolumeGap, part_volumes, volume_energy

TERMS = ("shape", "volume", "repulsion", "attraction", "total")
# An energy this small (in character heights squared) counts as zero for the convergence test,
# so that a pose already at its optimum (the identity transfer) stops instead of chasing round-off.
ENERGY_FLOOR = 1e-12


class Clock:
    """Wall time by phase: each lap is charged to the phase named, from the lap before."""

    def __init__(self, setup_seconds: float = 0.0):
        self.tic = time.perf_counter()
        self.start = self.tic - setup_seconds
        self.totals: dict[str, float] = {"setup": setup_seconds}

    def lap(self, phase: str) -> None:
        now = time.perf_counter()
        self.totals[phase] = self.totals.get(phase, 0.0) + now - self.tic
        self.tic = now

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


@dataclass(frozen=True)
class PoseTerms:
    """The energy of one pose, fixed over its iteration, in height units.

    pose (n, 3): the source pose; ground: its height or None; contacts: the pose's testable pairs, recorded
    contacts and groups; held: the contacts held, the pinned ground contacts among them; shape: the shape term
    for the pose; target_volumes (k,): the part volumes the volume term holds.
    """
    pose: np.ndarray
    ground: float | None
    contacts: ContactSetup
    held: SourceContacts
    shape: object
    target_volumes: np.ndarray


def pose_terms(template: Template, source_pose: np.ndarray, pins: tuple[np.ndarray, np.ndarray] | None = None,
               earlier: object = None) -> PoseTerms:
    """The PoseTerms of source_pose (n, 3): the contacts it holds (solver.terms.contact_setup), the shape term
    for it and its volume targets. pins: (vertex indices (p,), positions (p, 3)): ground contacts held there;
    earlier: the shape term of the frame before a warm start, which lends this one its state (see the shape
    term's ``for_pose``). Input units."""
    o, tp, t = template.options, template, template.options.contact_threshold_ratio
    pose, ground = source_pose / tp.scale, pose_ground(source_pose, tp.up, tp.scale, o.ground)
    contacts = contact_setup(tp.source_rest, pose, tp.faces, tp.segmentation, tp.geometry, tp.seam_free, o, ground,
                             tp.retreat)
    held = contacts.held
    if pins is not None:
        held = held.pin(np.asarray(pins[0], np.int64), np.asarray(pins[1], float) / tp.scale, o.pin_slack * t)
    if o.shape_term == "arap" and o.shape_contacts and len(held.pairs):
        # The pairs' attraction, weighted as in the total energy against the shape's, beyond what counts as
        # kept (KEPT_FACTOR t) only: within it the rigid pose step alone places the hand, as in the paper (with
        # the threshold t itself the hand bends onto what it touches: edge error +0.1-0.2 points on hands on hips).
        springs = pair_springs(tp.shape.data, held.pairs[:, 0], held.faces, held.bary,
                               tp.weights.attraction / max(o.gamma_shape, 1e-300), KEPT_FACTOR * t)
        shape = tp.shape.for_pose(pose, earlier, springs)
    else:
        shape = tp.shape.for_pose(pose, earlier)
    target_volumes = tp.target_volumes
    if o.volume_targets == "delta":
        # the pose's own volume change (skin compressed at a bent joint) carries over to the target
        target_volumes = target_volumes * part_volumes(pose, tp.geometry, tp.segmentation.n_parts) / tp.rest_volumes
    return PoseTerms(pose, ground, contacts, held, shape, target_volumes)


def pose_transfer_start(template: Template, source_pose: np.ndarray) -> np.ndarray:
    """(n, 3) deformation transfer of source_pose onto the target (input units): the start of a pose
    with no contact, where it carries the target's own rest-pose convention (limb directions)."""
    from solver.solve.deformation_transfer import deformation_transfer
    s = template.scale
    return deformation_transfer(TransferInputs(template.source_rest * s, source_pose,
                                               template.target_rest * s, template.faces, template.segmentation))


def starts_from_transfer(template: Template, terms: PoseTerms, start: np.ndarray | None) -> bool:
    """Whether a pose with no ``start`` given starts from its deformation transfer (options.start)."""
    o = template.options
    return start is None and (o.start == "deformation_transfer" or (o.start == "auto" and len(terms.held.pairs) == 0))


def largest_motion(V: np.ndarray, before: np.ndarray) -> float:
    """The largest distance a vertex moved from ``before`` to V (both (n, 3))."""
    return float(np.sqrt(np.max(squared_norms(V - before))))


def finite(V: np.ndarray, iteration: int, step: str) -> None:
    """SolveError naming ``iteration`` and ``step`` unless every coordinate of V (n, 3) is finite."""
    if not np.isfinite(V).all():
        bad = int(np.argmax(~np.isfinite(V).all(axis=1)))
        raise SolveError(iteration, step, f"non-finite coordinates (vertex {bad} first)")


class PoseIteration:
    """What one pose's iteration carries from one iteration to the next, in height units: the vertices V (n, 3),
    the shape term's frames at V, the part volumes at V, the pairs near a part, the rotation bounds, the
    extrapolation, the contact chains, the energies so far (history: a list per TERMS entry), the snapshots
    (input units, at options.snapshot_iterations), the iterations taken and whether they converged."""

    def __init__(self, template: Template, terms: PoseTerms, V: np.ndarray, cold: bool):
        tp, o = template, template.options
        self.template, self.terms, self.options = tp, terms, o
        self.step_options = PoseStepOptions.of(o)
        # Only a cold solve is extrapolated: a warm one starts near its answer, in a few iterations.
        self.chebyshev = Chebyshev(o.chebyshev_rho, o.chebyshev_start) if o.chebyshev_rho > 0 and cold else None
        self.older = None  # the iterate before V_before (see step), what an accelerated iterate is extrapolated from
        self.V = V
        self.aux = terms.shape.prepare(V)
        # Between two refreshes only the pairs near a part are tested (solver.terms.inside.near_pairs), and of those
        # only the ones that may have crossed their part's surface (NearPairs.penetrations); a refresh is due after
        # inside_refresh iterations, or once a vertex has moved half the margin less the common shift: two parts
        # then came at most a margin closer. A cold start's first steps move that far; a warm-started frame's
        # rarely do.
        self.near = None if o.inside_refresh == 1 else self._near_pairs(V)
        self.since = 0
        self.history = {k: [] for k in TERMS}
        self.record(V, self.residuals(V, self.penetrations(V)))
        self.snapshots = {0: V * tp.scale} if 0 in o.snapshot_iterations else {}
        self.calm, self.iteration, self.converged = 0, 0, False
        self.bounds = RotationBounds(len(tp.model.rotating), o.pose_max_angle, o.pose_adaptive_bounds)
        # Least change: every joint is pulled back to its turn in source_pose, as dear as the body it moves that
        # no contact asked to move (solver.solve.pose.prior_metric), and a chain's own turns as far as they move
        # none of its contacts (free_turn_prior). The chains join the parts of the held contacts
        # and, from the iteration they first do, any two parts not adjacent that sink into each other.
        seg = tp.segmentation
        self.turns, _ = part_motions(tp.source_rest, terms.pose, seg.labels, seg.n_parts)
        self.chain_pairs = {tuple(p) for p in held_part_pairs(terms.contacts.groups, terms.contacts.recorded,
                                                              seg.labels).tolist()}

    def _near_pairs(self, V: np.ndarray):
        o = self.options
        return near_pairs(V, self.template.geometry, self.terms.contacts.testable, o.inside_margin_ratio,
                          o.inside_test)

    def penetrations(self, V: np.ndarray) -> Penetrations:
        """The penetrations at V: of every testable pair, or of the near ones since the last search."""
        tp, o = self.template, self.options
        if self.near is None:
            return find_penetrations(V, tp.geometry, self.terms.contacts.testable, o.inside_test, tp.target_overlap)
        return self.near.penetrations(V, tp.geometry, o.inside_test, tp.target_overlap)

    def residuals(self, V: np.ndarray, pens: Penetrations) -> Residuals:
        """The contact residuals at V with the penetrations ``pens``."""
        tp = self.template
        return contact_residuals(V, pens, self.terms.held, self.options.contact_threshold_ratio, tp.up,
                                 self.terms.ground, tp.weights)

    def record(self, V: np.ndarray, res: Residuals) -> dict[str, float]:
        """Energies at V (appended to the history), with the shape term's frames and the contact residuals there;
        the part volumes kept for the next vertex step."""
        o, tp = self.options, self.template
        self.volumes = part_volumes(V, tp.geometry, tp.segmentation.n_parts)
        e_shape = self.terms.shape.energy(V, self.aux)
        e_vol = o.gamma_volume * volume_energy(self.volumes, self.terms.target_volumes)
        e_rep, e_att = res.energies(V)
        e = {"shape": e_shape, "volume": e_vol, "repulsion": e_rep, "attraction": e_att,
             "total": e_shape + e_vol + e_rep + e_att}
        for k, v in e.items():
            self.history[k].append(v)
        return e

    def prior(self, V: np.ndarray, c: np.ndarray, pens: Penetrations, res: Residuals) -> PosePrior | None:
        """The pose prior at V about the joints ``c`` (k, 3), the contact chains grown by the parts ``pens``
        sinks into each other; None without one (pose_prior 0, or the gradient pose step)."""
        o, tp, seg = self.options, self.template, self.template.segmentation
        if o.pose_prior == 0 or o.pose_step != "gauss-newton":
            return None
        sunk, count = np.unique(np.column_stack([seg.labels[pens.vertex], pens.part]), axis=0, return_counts=True)
        # Not two adjacent parts: their chain would be the joint between them, freed by a fold of that joint
        # or by skin crossing the fan that closes a part (the mouth's inside past the neck's cap as a short
        # body's neck is grown, which turned the head 19° on heldout_shoulder_rub_short_to_tall).
        deep = (count >= SUNK_VERTICES) & ~tp.geometry.adjacency[sunk[:, 0], sunk[:, 1]]
        self.chain_pairs.update(tuple(p) for p in sunk[deep].tolist())
        chain = seg.chains(np.array(sorted(self.chain_pairs), np.int64).reshape(-1, 2))
        carried = ~chain & (seg.parent >= 0) & chain[np.maximum(seg.parent, 0)]
        P = prior_metric(V, seg.labels, c, tp.model, chain, o.pose_prior, o.pose_prior_contact_joints)
        if o.pose_free_turns > 0:
            P += free_turn_prior(V, seg.labels, c, tp.model, chain, held_rows(self.terms.held, res), o.pose_prior,
                                 o.pose_free_turns)
        return PosePrior(pose_deviation(V, tp.target_rest, self.turns, seg.labels, tp.model, carried), P)

    def shape_step(self, V: np.ndarray, iteration: int) -> np.ndarray:
        """1. Vertex steps on shape and volume from V, each with the frames (or rotations) of the current mesh."""
        o, tp, shape = self.options, self.template, self.terms.shape
        for sub in range(o.vertex_substeps):
            if sub:
                self.aux = shape.prepare(V)
                self.volumes = part_volumes(V, tp.geometry, tp.segmentation.n_parts)
            gap = VolumeGap(self.volumes, self.terms.target_volumes, V, tp.geometry, tp.segmentation.labels,
                            o.gamma_volume)
            V = shape.step(V, self.aux, o.epsilon, gap)
        finite(V, iteration, "the shape step (shape and volume terms)")
        if tp.pieces:  # rigid pieces back to their shape: what presses on one yields, not the piece
            V = place_rigidly(V, tp.target_rest, tp.pieces)
        return V

    def contact_penetrations(self, V: np.ndarray) -> Penetrations:
        """The penetrations at V for the pose step, the near pairs searched again first where due."""
        self.since += 1
        if self.near is not None and (self.since >= self.options.inside_refresh or
                                      self.near.moved(V).max() > self.options.inside_margin_ratio / 2):
            self.near, self.since = self._near_pairs(V), 0
        return self.penetrations(V)

    def pose_move(self, V: np.ndarray, pens: Penetrations) -> tuple[np.ndarray, Residuals]:
        """2. One step on the rigid pose of the part tree for the contact energy at V: the vertices after it,
        and the residuals it took (their pairs and directions frozen at V)."""
        tp = self.template
        res = self.residuals(V, pens)
        c = joints(V, tp.segmentation, tp.geometry)
        delta = pose_step(res, V, c, tp.model, self.bounds, self.step_options, self.prior(V, c, pens, res))
        return apply_pose(V, delta, c, tp.model), res

    def step(self, iteration: int, clock: Clock) -> tuple[dict[str, float], float]:
        """One iteration from self.V: its energies, and the largest motion of a vertex in it."""
        V_before = self.V
        V = self.shape_step(V_before, iteration)
        clock.lap("vertex_step")
        pens = self.contact_penetrations(V)
        clock.lap("inside_test")
        try:
            V, res = self.pose_move(V, pens)
        except np.linalg.LinAlgError as exc:  # what a non-finite residual or prior makes of its eigenproblems
            raise SolveError(iteration, "the pose step (contact and prior terms)", f"no solution ({exc})") from None
        finite(V, iteration, "the pose step (contact and prior terms)")
        # the motion test reads the step itself, Φ(x_k) − x_k (the iteration's residual), not the extrapolation
        moved = largest_motion(V, V_before)
        if self.chebyshev is not None:
            V, self.older = self.chebyshev.extrapolate(iteration, V, self.older), V_before
        clock.lap("pose_step")
        # 3. frames of the new mesh, for the energy now and the next vertex step
        self.V, self.aux = V, self.terms.shape.prepare(V)
        e = self.record(V, res)
        bad = [k for k, v in e.items() if not np.isfinite(v)]
        if bad:
            raise SolveError(iteration, f"the {bad[0]} energy", f"{e[bad[0]]}")
        clock.lap("energy")
        return e, moved

    def settled(self, e: dict[str, float], moved: float) -> int:
        """The calm iterations in a row after one with energies ``e`` that moved a vertex by at most ``moved``."""
        o = self.options
        # Calm: the energy has stopped changing, or the mesh has stopped moving (ARAP keeps lowering its
        # energy by ~1 %/iteration long after no vertex moves by a visible amount).
        still = moved <= o.motion_tolerance_ratio
        before = self.history["total"][-2]
        if self.chebyshev is not None and e["total"] > before:
            self.chebyshev.restart()
        steady = abs(before - e["total"]) <= o.tolerance * max(before, ENERGY_FLOOR)
        self.calm = self.calm + 1 if still or steady else 0
        return self.calm

    def run(self, clock: Clock, after: Callable[[int, dict[str, float]], None] | None = None) -> None:
        """Iterations up to options.max_iterations, or until options.patience calm ones in a row after
        options.min_iterations; ``after`` is called with the iteration and its energies after every one."""
        o = self.options
        for self.iteration in range(1, o.max_iterations + 1):
            e, moved = self.step(self.iteration, clock)
            if self.iteration in o.snapshot_iterations:
                self.snapshots[self.iteration] = self.V * self.template.scale
            if after is not None:
                after(self.iteration, e)
            calm = self.settled(e, moved)
            if self.iteration >= o.min_iterations and calm >= o.patience:
                self.converged = True
                return

    def final_pose_steps(self) -> np.ndarray:
        """self.V after options.final_pose_steps pose steps with the shape held."""
        # A few pose steps with the shape held: the last vertex step's small penetrations are left to them
        # rather than to a next iteration that would reshape again.
        V = self.V
        for _ in range(self.options.final_pose_steps):
            V, _ = self.pose_move(V, self.penetrations(V))
        return V
