"""Pose sequences (paper section 6): per-frame transfer, warm starts, pinned feet, temporal filter.

Arrays in, arrays out; reading and writing files is solver.io.sequences.

- One ground for the whole sequence: with ``ground='auto'`` the lowest point
  over *all* source frames (a per-frame ground would move under a jump).
- Frame 0 (and the first frame of every chunk) starts cold, from the source
  frame. Frame k > 0 starts from the previous result carried by the source's
  per-part rigid motion: for each part P, R_P is the best rotation (Kabsch) of
  the source part from frame k-1 to frame k, and the start is
  ``source_k + R_P (result_{k-1} - source_{k-1})`` per vertex of P: the
  previous frame's shape offset turned with its part and laid on the new
  source frame, so seams stay closed (the offsets of two adjacent parts
  differ by (R_P - R_Q) times a small offset, not times the distance to the
  joint). Warm frames run between ``warm_min_iterations`` and
  ``warm_max_iterations`` iterations.
- Ground contacts present at frames k-1 and k (|height - ground| < t on the
  source, t the contact threshold) are pinned at their frame k-1 result
  positions: solve_pose's ``pins``, the term max(|v_k - v_{k-1}| - s, 0)² with
  the slack s = pin_slack·t (the paper: s = t).
- After solving, a zero-phase Butterworth low-pass (scipy filtfilt) of every
  vertex trajectory removes the per-frame jitter. The filter would pull a
  planted foot towards its neighbours in time (it smears the moment it lands
  and lifts off), so with ``lock_pins`` every ground contact is held at its
  mean position over its contact run, the correction fading out smoothly
  around it (see ``lock_pinned``).
- The filter also smooths away a contact held for a frame or two (a swinging hand brushing a thigh): with
  ``hold_contacts`` every frame's held contact pairs (recomputed from its source frame, as its solve held them)
  are put back where the raw solve had them relative to the surface point they touch, which the filter moved
  smoothly, the correction fading over the surface around them and over the frames around them (see
  ``hold_contacts``); the last step (resolve_frames) then removes what that pushed inside.
"""
import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from solver.terms.contact import SourceContacts, checked_pairs
from solver.terms.contact_setup import contact_setup
from solver.units import heights, up_vector
from solver.errors import InputError
from solver.options import TransferOptions
from solver.segmentation import part_motions
from solver.mesh import vertex_adjacency
from solver.solve.transfer import Progress, Template, resolve_pose, solve_pose

DEFAULT_FPS = 30.0
# Pinned-vertex corrections fade over this fraction of the height (≈ 5 cm at 1.75 m): a foot's size.
LOCK_RADIUS_RATIO = 0.03
# Held-contact corrections fade over this fraction of the height along the surface (≈ 10 cm at 1.75 m): a hand.
HOLD_RADIUS_RATIO = 0.06
# Rounds of the held contacts' corrections in a frame (see hold_contacts)
HOLD_ROUNDS = 6
# Edge rings over which the warm start blends the rotations of two parts at their seam.
SEAM_RINGS = 16


# caps of the iteration budget of a warm frame (a single pose caps max_iterations at 5000; a warm frame
# starts near its result, so a tighter cap) and of the chunk layout
WARM_ITERATIONS_MAX = 100
CHUNK_FRAMES_MAX = 10_000
CHUNK_OVERLAP_MAX = 100
# a chunked sequence may cost at most this many frame solves per frame (overlaps included)
FRAME_SOLVES_PER_FRAME_MAX = 2


class SequenceOptions(BaseModel):
    """How a pose sequence is solved and smoothed (the per-frame solve takes TransferOptions)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    fps: float | None = Field(None, ge=0.1, le=1000, description=(
        "Frame rate of the sequence; unset: the file's own (glTF animation), else 30."))
    animation: str | None = Field(None, min_length=1, max_length=200, description=(
        "A skinned, animated source (source_animated): the animation to retarget, by name or index; unset: "
        "its first (the report's source_read lists them)."))
    mesh: str | None = Field(None, min_length=1, max_length=200, description=(
        "A skinned, animated source holding several characters: the one to read, by its skin's, a mesh's or "
        "a node's name (the refusal of a file with several lists them)."))
    rig_out: Literal["auto", "skeletal", "vertex"] = Field("auto", description=(
        "How the result is delivered: 'skeletal' as an animation of the target's own joints (a skinned glTF/GLB "
        "target: rotation keys on its joints, translation on its root, corrective morph targets where skinning "
        "does not reach the solved surface; a target with no skin and a skinned source: the source's skeleton "
        "carried onto the target's mesh, which comes back rigged), 'vertex' as one morph target per frame, "
        "'auto' skeletal for a skinned target and vertex otherwise. A skeletal .usdc is UsdSkel (the same skeleton, clip and correctives "
        "as blend shapes); the .npz and .zip results hold the delivered frames."))
    corrective_tolerance: float = Field(0.001, gt=0, le=0.1, description=(
        "A skeletal result's correctives bring 99 % of the delivered vertices within this distance (metres, "
        "glTF's unit) of the solved frames."))
    warm_start: bool = Field(True, description=(
        "Start frame k from frame k-1's result carried by the source's per-part rigid motion "
        "(false: every frame starts cold from its source frame, with the full iteration budget)."))
    warm_min_iterations: int = Field(2, ge=1, le=WARM_ITERATIONS_MAX, description=(
        "Least iterations of a warm-started frame; after them it stops at its first calm iteration (see "
        "TransferOptions.patience): it started near its result, one iteration that moves no vertex by more "
        "than motion_tolerance_ratio shows it is there."))
    warm_max_iterations: int = Field(3, ge=1, le=WARM_ITERATIONS_MAX, description=(
        "Iteration cap of a warm-started frame (it starts near its result; more iterations let a chain drift "
        "from what a cold solve of the frame gives, see docs/sequences.md)."))
    warm_verify_kept: float = Field(0.1, ge=0, le=1, description=(
        "A warm-started frame that holds fewer than this share of its contact pairs within t (a contact's "
        "onset: three iterations do not bring a hand the further way onto a bigger body) is solved on from its "
        "result with a cold frame's iteration budget; 0: never."))
    warm_final_pose_steps: int = Field(1, ge=0, le=50, description=(
        "final_pose_steps of a warm-started frame (what they leave inside a part, the last step moves out on "
        "the delivered frames)."))
    translation_damping: float = Field(1.0, ge=0, description=(
        "pose_translation_damping of every frame: a frame's pose step follows the source's motion, and an "
        "undamped root translation overshot by millimetres from one iteration to the next, each frame stopping "
        "at another phase of it (docs/sequences.md)."))
    contact_joint_prior: float = Field(0.3, ge=0, le=1, description=(
        "pose_prior_contact_joints of every frame: the joints a contact needs are held to the source's turn "
        "too, by this fraction of the prior (free, the spine of a warm chain leaned further frame by frame)."))
    pin_ground: bool = Field(True, description=(
        "Pin ground contacts present at frames k-1 and k to their frame k-1 result (paper section 6)."))
    filter: bool = Field(True, description="Low-pass filter the vertex trajectories after solving.")
    cutoff_hz: float = Field(2.0, gt=0, description=(
        "Cut-off frequency of the Butterworth low-pass, Hz (of the offsets by default: the source's own motion "
        "is not filtered, so the cut-off can sit below it)."))
    filter_order: int = Field(2, ge=1, le=8, description=(
        "Butterworth order; filtfilt runs it forwards and backwards (zero phase, twice the order)."))
    filter_signal: Literal["positions", "offsets"] = Field("offsets", description=(
        "'offsets': filter result - source and add the source back, so the source's own motion passes "
        "unfiltered and only the solver's frame-to-frame jitter is removed. 'positions': filter the result "
        "trajectories themselves (the paper; a cut-off low enough for the jitter also smooths the motion)."))
    lock_pins: bool = Field(True, description=(
        "After filtering, hold every pinned ground contact where it was in the previous frame, the correction "
        "fading out over the foot (feet do not slide)."))
    hold_contacts: bool = Field(True, description=(
        "After filtering, put every held contact pair of every frame (a hand on a hip, a hand brushing a thigh) "
        "back where the raw solve had it relative to the surface point it touches, the correction fading over "
        "the surface and the frames around it (the filter smooths a contact held a frame or two away)."))
    chunk_frames: int = Field(16, ge=0, le=CHUNK_FRAMES_MAX, description=(
        "Solve the sequence in chunks of this many frames, each starting cold (0: one warm-started chain). The "
        "service runs the chunks in parallel; the local run solves the same chunks one after the other, so both "
        "give the same result whatever the number of workers."))
    chunk_overlap: int = Field(6, ge=0, le=CHUNK_OVERLAP_MAX, description=(
        "Frames before its own that a chunk also solves, to warm up its chain; the last chunk_blend of them are "
        "cross-faded with the previous chunk's, the others discarded. Less than chunk_frames."))
    chunk_blend: int = Field(5, ge=0, le=CHUNK_OVERLAP_MAX,
                             description="Overlap frames cross-faded between consecutive chunks.")
    quality_every: int = Field(1, ge=0, le=CHUNK_FRAMES_MAX, description=(
        "The service measures every this-many-th result frame (penetrations, contacts, shape; about 1 s a frame "
        "on a 14k-vertex body); 0: none."))

    @model_validator(mode="after")
    def _cross_checks(self):
        if self.chunk_frames > 0 and self.chunk_overlap >= self.chunk_frames:
            raise ValueError(f"chunk_overlap ({self.chunk_overlap}) must be less than chunk_frames "
                             f"({self.chunk_frames})")
        return self


@dataclass
class SequenceProgress:
    """What the progress callback of a sequence receives after every iteration of every frame."""
    frame: int            # index in the sequence (0-based)
    frames: int           # frames in the sequence
    done: int             # frames finished before this one
    iteration: int
    max_iterations: int
    energies: dict[str, float]
    elapsed: float


@dataclass
class FrameReport:
    """Per-frame figures: JSON-ready via dataclasses.asdict."""
    frame: int
    warm: bool
    iterations: int
    converged: bool
    seconds: float
    pinned: int
    contacts: dict
    penetrations: dict
    final_energy: float
    chunk: int = 0


@dataclass
class SolvedFrames:
    """Raw per-frame results of a run of consecutive frames (before filtering).

    vertices (F, n, 3); pinned (F, n) bool: the vertices held at the previous
    frame's result in each frame.
    """
    vertices: np.ndarray
    pinned: np.ndarray
    reports: list[FrameReport]
    seconds: float


@dataclass
class SequenceResult:
    """A retargeted sequence: ``frames`` (F, n, 3) filtered (or raw if not), in the input's units."""
    frames: np.ndarray
    raw: np.ndarray
    faces: np.ndarray
    fps: float
    ground: float | None
    pinned: np.ndarray
    reports: list[FrameReport]
    seconds: float
    options: TransferOptions
    sequence_options: SequenceOptions
    timings: dict = field(default_factory=dict)

    def report(self) -> dict:
        reports = [dataclasses.asdict(r) for r in self.reports]
        warm = [r["seconds"] for r in reports if r["warm"]]
        cold = [r["seconds"] for r in reports if not r["warm"]]
        return {"frames": len(self.frames), "fps": self.fps, "ground": self.ground, "seconds": self.seconds,
                "timings": self.timings,
                "seconds_per_frame": {"cold_mean": float(np.mean(cold)) if cold else None,
                                      "warm_mean": float(np.mean(warm)) if warm else None},
                "iterations_per_frame": {
                    "cold_mean": float(np.mean([r["iterations"] for r in reports if not r["warm"]] or [np.nan])),
                    "warm_mean": float(np.mean([r["iterations"] for r in reports if r["warm"]] or [np.nan]))},
                "per_frame": reports, "options": self.options.model_dump(),
                "sequence_options": self.sequence_options.model_dump()}


# -- checks and the shared ground ---------------------------------------------------------

def check_frames(frames, n_vertices: int, name: str = "source_frames") -> np.ndarray:
    """(F, n, 3) float64 frames, or InputError naming the first bad frame."""
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[2] != 3:
        raise InputError(name, f"frames must be an array (frames, vertices, 3), got shape {frames.shape}")
    if len(frames) == 0:
        raise InputError(name, "has no frames")
    if frames.shape[1] != n_vertices:
        raise InputError(name, f"frame 0 has {frames.shape[1]} vertices, source_rest has {n_vertices}")
    frames = frames.astype(np.float64)
    bad = ~np.isfinite(frames).all(axis=(1, 2))
    if bad.any():
        raise InputError(name, f"frame {int(np.argmax(bad))} has non-finite coordinates")
    return frames


def sequence_ground(frames: np.ndarray, options: TransferOptions) -> float | None:
    """The ground height of the whole sequence in input units: options.ground, 'auto' = lowest point of all frames."""
    if options.ground == "none":
        return None
    if options.ground == "auto":
        return float(min(heights(f, up_vector(options.up)).min() for f in frames))
    return float(options.ground)


def with_sequence_ground(options: TransferOptions, ground: float | None) -> TransferOptions:
    """options with the ground fixed to a number (or 'none'), the same for every frame."""
    return options.model_copy(update={"ground": "none" if ground is None else float(ground)})


# -- warm start: per-part rigid motion ----------------------------------------------------

def seam_weights(faces: np.ndarray, labels: np.ndarray, n_parts: int, rings: int = SEAM_RINGS) -> np.ndarray:
    """(n, k) per-vertex part weights: the one-hot labels averaged ``rings`` times over the mesh's edges.

    Rows sum to 1; a vertex further than ``rings`` edges from every seam keeps weight 1 on its own part.
    """
    import scipy.sparse as sp
    n = len(labels)
    A = vertex_adjacency(faces, n) + sp.identity(n, format="csr")
    A = sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A
    W = np.zeros((n, n_parts))
    W[np.arange(n), labels] = 1.0
    for _ in range(rings):
        W = A @ W
    return W


def carry_forward(previous_result: np.ndarray, previous_source: np.ndarray, source: np.ndarray,
                  labels: np.ndarray, n_parts: int, weights: np.ndarray | None = None) -> np.ndarray:
    """Warm start of a frame: source + R (previous_result - previous_source), R the rotation of each part.

    weights (n, k) (see seam_weights) blends the rotated offsets of the parts
    near a seam, so that the start has no step there; None: each vertex turns
    with its own part only.
    """
    R, _ = part_motions(previous_source, source, labels, n_parts)
    offset = previous_result - previous_source
    if weights is None:
        return source + np.einsum("nij,nj->ni", R[labels], offset)
    rotated = np.einsum("kij,nj->nki", R, offset)  # (n, k, 3): the offset turned by every part
    return source + np.einsum("nk,nki->ni", weights, rotated)


def ground_contacts(V: np.ndarray, up: np.ndarray, ground: float | None, t: float) -> np.ndarray:
    """(n,) bool: vertices within t of the ground (solver.terms.contact.record_contacts's definition)."""
    if ground is None:
        return np.zeros(len(V), bool)
    return np.abs(heights(V, up) - ground) < t


# -- the per-frame loop ---------------------------------------------------------------------

def sequence_template(template: Template, ground: float | None) -> Template:
    """The template with one numeric ground for every frame (options.ground fixed)."""
    return dataclasses.replace(template, options=with_sequence_ground(template.options, ground))


def frame_templates(template: Template, seq: SequenceOptions) -> tuple[Template, Template]:
    """The templates of a sequence's cold frames and of its warm-started frames.

    Neither resolves penetrations: the delivered (filtered) frames are resolved
    once, in finish_frames, and resolving the raw frames too cost as much again.
    Both damp the translation and hold the contact joints (seq.translation_damping,
    seq.contact_joint_prior). A warm frame starts near its result: it gets the
    seq.warm_* budget, and no search of near pairs on a count of iterations
    (only once a vertex has moved half the margin).
    """
    o = template.options.model_copy(update={"resolve_penetrations": False,
                                            "pose_translation_damping": seq.translation_damping,
                                            "pose_prior_contact_joints": seq.contact_joint_prior})
    least = min(seq.warm_min_iterations, seq.warm_max_iterations)
    warm = o.model_copy(update={
        "min_iterations": least, "patience": 1, "max_iterations": seq.warm_max_iterations,
        "inside_refresh": 50,  # the option's cap: in a warm frame (a few iterations) only motion triggers a search
        "final_pose_steps": seq.warm_final_pose_steps})
    return dataclasses.replace(template, options=o), dataclasses.replace(template, options=warm)


def solve_frames(template: Template, frames: np.ndarray, seq: SequenceOptions | None = None,
                 progress: Callable[[SequenceProgress], None] | None = None, frame_offset: int = 0,
                 total_frames: int | None = None) -> SolvedFrames:
    """Solve consecutive source frames (F, n, 3), the first cold, the others warm (if seq.warm_start).

    template must have a numeric ground (see sequence_template) so that every
    frame shares it. frame_offset/total_frames: where these frames sit in the
    whole sequence, for progress only (chunks of a longer sequence).
    """
    seq = seq or SequenceOptions()
    o = template.options
    if o.ground == "auto":
        raise ValueError("solve_frames needs one ground for all frames: use sequence_template(template, ground)")
    seg = template.segmentation
    labels, k = seg.labels, seg.n_parts
    up = template.up
    ground = None if o.ground == "none" else float(o.ground)
    t_abs = o.contact_threshold_ratio * template.scale
    cold_tp, warm_tp = frame_templates(template, seq)
    total = total_frames or (frame_offset + len(frames))
    blend = seam_weights(template.faces, labels, k) if seq.warm_start and len(frames) > 1 else None
    tic = time.perf_counter()
    out = np.empty_like(frames)
    pinned = np.zeros(frames.shape[:2], bool)
    reports: list[FrameReport] = []
    previous_contacts, previous = None, None
    anchor = np.zeros(frames.shape[1:])
    for f, source in enumerate(frames):
        warm = f > 0 and seq.warm_start
        contacts_now = ground_contacts(source, up, ground, t_abs)
        pins = None
        if f > 0 and seq.pin_ground and ground is not None:
            held = np.flatnonzero(contacts_now & previous_contacts)
            # a contact that was already pinned keeps its pin (no drift by up to t a frame); a new one is
            # pinned where frame f-1 put it
            fresh = ~pinned[f - 1, held]
            anchor[held[fresh]] = out[f - 1][held[fresh]]
            if len(held):
                pins = (held, anchor[held])
                pinned[f, held] = True
        start = carry_forward(out[f - 1], frames[f - 1], source, labels, k, blend) if warm else None

        def step(p: Progress, f=f):
            if progress is not None:
                progress(SequenceProgress(frame=frame_offset + f, frames=total, done=frame_offset + f,
                                          iteration=p.iteration, max_iterations=p.max_iterations,
                                          energies=p.energies, elapsed=time.perf_counter() - tic))

        result = solve_pose(warm_tp if warm else cold_tp, source, progress=step, start=start, pins=pins,
                            previous=previous if warm else None)
        if warm and result.contacts["pairs_within_t"] < seq.warm_verify_kept * result.contacts["pairs"]:
            again = solve_pose(cold_tp, source, progress=step, start=result.vertices, pins=pins, previous=result)
            again.iterations += result.iterations
            again.seconds += result.seconds
            result = again
        previous = result
        out[f] = result.vertices
        previous_contacts = contacts_now
        reports.append(FrameReport(frame=frame_offset + f, warm=warm, iterations=result.iterations,
                                   converged=result.converged, seconds=result.seconds,
                                   pinned=int(pinned[f].sum()), contacts=result.contacts,
                                   penetrations=result.penetrations,
                                   final_energy=float(result.energy["total"][-1])))
    return SolvedFrames(vertices=out, pinned=pinned, reports=reports, seconds=time.perf_counter() - tic)


# -- the temporal filter --------------------------------------------------------------------

def lowpass(X: np.ndarray, fps: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass of X along axis 0 (frames); X unchanged if too short or cutoff ≥ Nyquist."""
    from scipy.signal import butter, filtfilt
    nyquist = 0.5 * fps
    if cutoff_hz >= nyquist or len(X) < 2:
        return X.copy()
    b, a = butter(order, cutoff_hz / nyquist)
    padlen = min(3 * max(len(a), len(b)), len(X) - 1)
    return filtfilt(b, a, X, axis=0, padlen=padlen, padtype="odd")


def contact_runs(pinned: np.ndarray) -> np.ndarray:
    """(F, n) int: for each frame and vertex, the id (> 0) of the ground-contact run it is held in, or 0.

    A run of vertex i is a maximal stretch of frames where it is pinned, plus
    the frame before (where the contact began, the pin's position).
    """
    held = pinned.copy()
    held[:-1] |= pinned[1:]
    starts = held & ~np.vstack([np.zeros((1, held.shape[1]), bool), held[:-1]])
    ids = np.cumsum(starts.ravel()).reshape(held.shape)  # increasing ids, row-major
    # the id of a run is the id at its first frame: carry it down the frames of the run
    run = np.where(starts, ids, 0)
    for f in range(1, len(run)):
        run[f] = np.where(held[f] & ~starts[f], run[f - 1], run[f])
    return run


def lock_pinned(filtered: np.ndarray, pinned: np.ndarray, radius: float) -> np.ndarray:
    """Filtered frames with every ground contact held still over each of its contact runs.

    The filter and the pin's slack (the pinned term is free within t) let a
    planted vertex move a little from frame to frame. Over each run (see
    contact_runs) the vertex is put at its mean position over the run, so it
    does not move at all while planted and the corrections c are as small as
    a still position allows. Moving the held vertices alone would dent the
    surface at the border of the held set, so each vertex within 3 radius of a
    held one moves by c of its nearest held vertex times exp(-(d / radius)²),
    d the distance to it: exactly c on the held vertices, fading smoothly to 0
    across the foot.
    """
    from scipy.spatial import cKDTree
    out = filtered.copy()
    runs = contact_runs(pinned)
    if not runs.any():
        return out
    frame_idx, vertex_idx = np.nonzero(runs)
    ids = runs[frame_idx, vertex_idx]
    n_runs = int(ids.max()) + 1
    sums = np.zeros((n_runs, 3))
    np.add.at(sums, ids, filtered[frame_idx, vertex_idx])
    counts = np.bincount(ids, minlength=n_runs)
    target = sums / np.maximum(counts, 1)[:, None]
    for f in np.unique(frame_idx):
        idx = np.flatnonzero(runs[f])
        correction = target[runs[f, idx]] - filtered[f, idx]
        dist, nearest = cKDTree(filtered[f, idx]).query(filtered[f], distance_upper_bound=3 * radius)
        near = np.isfinite(dist)
        w = np.exp(-(dist[near] / radius) ** 2)
        out[f, near] += w[:, None] * correction[nearest[near]]
        out[f, idx] = target[runs[f, idx]]
    return out


def frame_held_pairs(template: Template, pose: np.ndarray) -> SourceContacts:
    """The contacts the solve of source frame ``pose`` (n, 3, input units) holds (solver.terms.contact_setup, as
    solver.solve.iteration.pose_terms sets them up): their pairs' vertices, faces and barycentric points."""
    tp, o = template, template.options
    ground = None if o.ground == "none" else float(o.ground) / tp.scale
    return contact_setup(tp.source_rest, pose / tp.scale, tp.faces, tp.segmentation, tp.geometry, tp.seam_free, o,
                         ground, tp.retreat).held


def surface_graph(V: np.ndarray, faces: np.ndarray):
    """(n, n) sparse matrix of the mesh's edges weighted by their lengths in V (n, 3): distances along the surface."""
    import scipy.sparse as sp
    e = np.unique(np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    w = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    return sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(V), len(V))).tocsr()


def held_corrections(filtered: np.ndarray, raw: np.ndarray, held: SourceContacts) -> tuple[np.ndarray, np.ndarray]:
    """(h,) the distinct held vertices of one frame and (h, 3) what each must move so that it sits where the raw
    solve had it relative to the surface point it touches (followed into the filtered frame): filtered and raw
    (n, 3) of that frame. A vertex of several pairs takes the mean of their corrections."""
    i = held.pairs[:, 0]
    touched = lambda V: np.einsum("ck,ckj->cj", held.bary, V[held.faces])  # noqa: E731
    wanted = touched(filtered) + raw[i] - touched(raw)
    vertices, which = np.unique(i, return_inverse=True)
    sums = np.zeros((len(vertices), 3))
    np.add.at(sums, which, wanted - filtered[i])
    return vertices, sums / np.bincount(which)[:, None]


def hold_contacts(filtered: np.ndarray, raw: np.ndarray, source: np.ndarray, template: Template, fps: float,
                  cutoff_hz: float) -> np.ndarray:
    """Filtered frames (F, n, 3) with every held contact pair of every frame put back where the raw solve had it.

    The filter smooths the offsets of a contact held a frame or two (a swinging hand brushing a thigh) towards
    the free frames around it: the hand ends 12-23 mm off the thigh. In each frame the held pairs of its source
    frame (frame_held_pairs) take held_corrections: the raw solve's placement relative to the point they touch,
    which the filter moved smoothly with its surface. Moving them alone would tear the surface and step in time,
    so each correction fades with exp(-(d / r)²) of the distance d along the surface (the target's rest, r =
    HOLD_RADIUS_RATIO of the height, within 3 r) from the nearest held vertex, and in time with exp(-(Δt / τ)²)
    from the nearest frame that corrects the vertex, τ = 1 / (2π cutoff_hz) the filter's own time scale: exact on
    the held vertices of their frame, the brief contact's approach and departure smoothed as the filter's.
    Input units; template with the sequence's ground (sequence_template).
    """
    from scipy.sparse.csgraph import dijkstra
    radius = HOLD_RADIUS_RATIO * template.scale
    graph = surface_graph(template.target_rest * template.scale, template.faces)
    correction = np.zeros_like(filtered)
    keyed = np.zeros(filtered.shape[:2], bool)
    for f, pose in enumerate(source):
        held = frame_held_pairs(template, pose)
        if not len(held.pairs):
            continue
        vertices = np.unique(held.pairs[:, 0])
        dist, _, nearest = dijkstra(graph, indices=vertices, min_only=True, limit=3 * radius,
                                    return_predecessors=True)
        near = np.isfinite(dist)
        at, w = np.searchsorted(vertices, nearest[near]), np.exp(-(dist[near] / radius) ** 2)[:, None]
        # Both surfaces of a contact hold pairs (the hand's vertices on the thigh, the thigh's on the hand), each
        # put back against the other where the other is now: half of every correction a round, so that two that
        # face each other close their gap together, and a one-sided one converges (1 - 2^-HOLD_ROUNDS of it).
        for _ in range(HOLD_ROUNDS):
            _, c = held_corrections(filtered[f] + correction[f], raw[f], held)
            correction[f, near] += 0.5 * w * c[at]
        keyed[f, near] = True
    if not keyed.any():
        return filtered.copy()
    return filtered + faded_in_time(correction, keyed, fps / (2 * np.pi * cutoff_hz))


def faded_in_time(correction: np.ndarray, keyed: np.ndarray, tau_frames: float) -> np.ndarray:
    """(F, n, 3) corrections ``correction`` kept where ``keyed`` (F, n) and, in the other frames, the nearest keyed
    frame's times exp(-(Δ / tau_frames)²), Δ the frames between them (0 for a vertex keyed in no frame)."""
    frames = np.arange(len(keyed))[:, None]
    big = len(keyed) + 1
    # the nearest keyed frame of every (frame, vertex), from before and from after
    before = np.maximum.accumulate(np.where(keyed, frames, -big), axis=0)
    after = np.minimum.accumulate(np.where(keyed, frames, 2 * big)[::-1], axis=0)[::-1]
    nearest = np.where(frames - before <= after - frames, before, after)
    found = (nearest >= 0) & (nearest < len(keyed))
    f, v = np.nonzero(found)
    out = np.zeros_like(correction)
    out[f, v] = np.exp(-((f - nearest[f, v]) / tau_frames) ** 2)[:, None] * correction[nearest[f, v], v]
    return out


def smooth_frames(raw: np.ndarray, source: np.ndarray, pinned: np.ndarray, fps: float, seq: SequenceOptions,
                  lock_radius: float, template: Template | None = None) -> np.ndarray:
    """The temporal filter of seq applied to raw results (F, n, 3), then the pins locked (if seq.lock_pins) and,
    given the template (with the sequence's ground), the held contacts put back (if seq.hold_contacts).

    lock_radius: input units (see lock_pinned); LOCK_RADIUS_RATIO of the character's height.
    """
    out = raw.copy()
    filtered = seq.filter and len(raw) >= 3
    if filtered:
        if seq.filter_signal == "offsets":
            out = source + lowpass(raw - source, fps, seq.cutoff_hz, seq.filter_order)
        else:
            out = lowpass(raw, fps, seq.cutoff_hz, seq.filter_order)
    if seq.lock_pins and pinned.any():
        out = lock_pinned(out, pinned, lock_radius)
    if filtered and seq.hold_contacts and template is not None:
        out = hold_contacts(out, raw, source, template, fps, seq.cutoff_hz)
    return out


def resolve_frames(template: Template, source: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Frames (F, n, 3) with whatever the filter moved inside another part or below the ground pushed
    out again: the last step of a single transfer (solver.solve.resolve) on every filtered frame, so that the
    animation that is delivered, not only each raw frame, has nothing inside anything. Input units;
    template with the sequence's numeric ground (see sequence_template)."""
    o, s = template.options, template.scale
    ground = None if o.ground == "none" else float(o.ground) / s
    out = np.empty_like(frames)
    for f, (pose, V) in enumerate(zip(source, frames)):
        testable = checked_pairs(template.seam_free, pose / s, template.segmentation, template.geometry,
                                 o.inside_test)
        # the displacement only, so that what does not move keeps its exact coordinates
        out[f] = V + (resolve_pose(template, V / s, testable, ground)[0] - V / s) * s
    return out


def finish_frames(raw: np.ndarray, source: np.ndarray, pinned: np.ndarray, fps: float, seq: SequenceOptions,
                  template: Template) -> np.ndarray:
    """The delivered frames: raw results (F, n, 3) filtered, their pins locked and their held contacts put back
    (smooth_frames), then resolved (resolve_frames) if the template's options resolve penetrations."""
    out = smooth_frames(raw, source, pinned, fps, seq, LOCK_RADIUS_RATIO * template.scale, template)
    return resolve_frames(template, source, out) if template.options.resolve_penetrations else out


# -- chunks ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Chunk:
    """Chunk ``index`` solves frames [first, stop) and owns [start, stop) (first <= start)."""
    index: int
    first: int
    start: int
    stop: int

    @property
    def frames(self) -> int:
        return self.stop - self.first


def chunk_plan(n_frames: int, seq: SequenceOptions) -> list[Chunk]:
    """The chunks of a sequence of n_frames: a function of the frame count and seq only, never of the workers.

    InputError('sequence.chunk_overlap') if they would cost more than FRAME_SOLVES_PER_FRAME_MAX frame solves
    per frame (overlaps included)."""
    size = seq.chunk_frames if seq.chunk_frames > 0 else max(n_frames, 1)
    chunks = []
    for c, start in enumerate(range(0, n_frames, size)):
        chunks.append(Chunk(c, max(0, start - seq.chunk_overlap), start, min(n_frames, start + size)))
    solves = sum(c.frames for c in chunks)
    if solves > FRAME_SOLVES_PER_FRAME_MAX * max(n_frames, 1):
        raise InputError("sequence.chunk_overlap", f"{len(chunks)} chunks of {seq.chunk_frames} frames overlapping "
                                                   f"by {seq.chunk_overlap} make {solves} frame solves for "
                                                   f"{n_frames} frames, more than {FRAME_SOLVES_PER_FRAME_MAX} per "
                                                   "frame")
    return chunks


def assemble_chunks(plan: list[Chunk], solved: list[SolvedFrames], seq: SequenceOptions) -> tuple[np.ndarray, np.ndarray]:
    """Raw frames (F, n, 3) and pinned flags (F, n) of a chunked solve.

    Each frame comes from the chunk that owns it, except the last chunk_blend
    frames before a chunk's start, which blend the previous chunk's result
    into this chunk's with weights 1/(b+1) ... b/(b+1): a chunk's cold start
    differs from the previous chunk's warm chain by a few mm (the solver is
    not converged to that precision), and the fade spreads the difference over
    the blend instead of a jump. Pinned flags are the owner's, or of either
    chunk in the blend.
    """
    n_frames = plan[-1].stop
    raw = np.empty((n_frames, *solved[0].vertices.shape[1:]))
    pinned = np.zeros(raw.shape[:2], bool)
    for chunk, part in zip(plan, solved):
        own = slice(chunk.start, chunk.stop)
        raw[own] = part.vertices[chunk.start - chunk.first:]
        pinned[own] = part.pinned[chunk.start - chunk.first:]
    for chunk, part in zip(plan[1:], solved[1:]):
        blend = min(seq.chunk_blend, chunk.start - chunk.first)
        for j in range(blend):
            f = chunk.start - blend + j
            w = (j + 1) / (blend + 1)
            mine = part.vertices[f - chunk.first]
            raw[f] = (1 - w) * raw[f] + w * mine
            pinned[f] |= part.pinned[f - chunk.first]
    return raw, pinned


def solve_chunk(template: Template, frames: np.ndarray, chunk: Chunk, seq: SequenceOptions,
                progress: Callable[[SequenceProgress], None] | None = None) -> SolvedFrames:
    """Solve the frames of one chunk (template with the sequence's ground, see sequence_template)."""
    solved = solve_frames(template, frames[chunk.first:chunk.stop], seq, progress, frame_offset=chunk.first,
                          total_frames=len(frames))
    for r in solved.reports:
        r.chunk = chunk.index
    return solved


# -- everything -----------------------------------------------------------------------------

def retarget_sequence(template: Template, frames: np.ndarray, seq: SequenceOptions | None = None,
                      fps: float | None = None,
                      progress: Callable[[SequenceProgress], None] | None = None) -> SequenceResult:
    """Retarget a sequence of source frames (F, n, 3) of template's source: solve every chunk, then filter.

    fps: the sequence's frame rate (seq.fps wins if set; default 30). The
    chunks are solved one after the other; the service solves the same chunks
    in parallel and assembles them the same way (worker.sequence_jobs).
    """
    seq = seq or SequenceOptions()
    frames = check_frames(frames, len(template.source_rest))
    rate = float(seq.fps or fps or DEFAULT_FPS)
    tic = time.perf_counter()
    ground = sequence_ground(frames, template.options)
    tp = sequence_template(template, ground)
    plan = chunk_plan(len(frames), seq)
    solved = [solve_chunk(tp, frames, chunk, seq, progress) for chunk in plan]
    raw, pinned = assemble_chunks(plan, solved, seq)
    t_solve = time.perf_counter() - tic
    smoothed = finish_frames(raw, frames, pinned, rate, seq, tp)
    reports = [r for chunk, part in zip(plan, solved) for r in part.reports]
    return SequenceResult(frames=smoothed, raw=raw, faces=template.faces, fps=rate, ground=ground,
                          pinned=pinned, reports=reports, seconds=time.perf_counter() - tic,
                          options=tp.options, sequence_options=seq,
                          timings={"setup": template.seconds, "solve": t_solve,
                                   "finish": time.perf_counter() - tic - t_solve})


# -- measures -------------------------------------------------------------------------------

def second_difference(frames: np.ndarray) -> float:
    """Mean |x_{k+1} - 2 x_k + x_{k-1}| over vertices and inner frames (input units): jitter/acceleration."""
    if len(frames) < 3:
        return 0.0
    return float(np.linalg.norm(frames[2:] - 2 * frames[1:-1] + frames[:-2], axis=2).mean())


def pin_drift(frames: np.ndarray, pinned: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F,) largest horizontal motion, from frame k-1 to k, of the vertices pinned in frame k (0 where none)."""
    drift = np.zeros(len(frames))
    for f in np.flatnonzero(pinned.any(axis=1)):
        d = frames[f, pinned[f]] - frames[f - 1, pinned[f]]
        d -= np.outer(d @ up, up)
        drift[f] = np.linalg.norm(d, axis=1).max()
    return drift
