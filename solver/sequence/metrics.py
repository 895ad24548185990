"""Quality of a retargeted sequence: the single-pose measures per frame, summarised, plus the temporal ones.

Per frame: solver.evaluation.metrics.measure against that frame's own source pose
(penetrations, contacts kept, shape), with the sequence's one ground.
Summary: mean over frames and the worst frame of each headline figure.
Temporal: smoothness (mean second difference of the vertex trajectories,
result against source) and foot sliding (horizontal motion of pinned ground
contacts from one frame to the next).
Contact frames: the frames whose source holds part-to-part contact pairs, and the share of them kept, by pairs
(at least FRAME_PAIRS_KEPT of the frame's held pairs within 2t of the point they touched) and on the surface
(every held group has a vertex within 2t of the surface of the part it touches), beside the smoothness ratio:
a filter can smooth a brief contact away.
"""
import igl
import numpy as np

from solver.evaluation.metrics import MM, MetricSetup, measure, metric_setup
from solver.terms.contact import KEPT_FACTOR
from solver.options import TransferOptions
from solver.sequence.solve import ground_contacts, pin_drift, second_difference
from solver.units import character_height, up_vector
from solver.io.transfer_inputs import validate_inputs

# (name, path in the measure() dict, worst = max or min)
HEADLINES = (
    ("penetrating_vertices", ("penetration", "non_adjacent", "vertices"), max),
    ("penetration_max_depth_mm", ("penetration", "non_adjacent", "max_depth_mm"), max),
    ("adjacent_off_seam_vertices", ("penetration", "adjacent_off_seam", "vertices"), max),
    ("below_ground_vertices", ("penetration", "below_ground", "vertices"), max),
    ("contacts_kept_fraction", ("contacts", "pairs_kept_fraction"), min),
    ("ground_kept_fraction", ("contacts", "ground_kept_fraction"), min),
    ("edge_error_mean_pct", ("shape", "edge_error_mean_pct"), max),
    ("volume_error_mean_pct", ("shape", "volume_error_mean_pct"), max),
    ("pieces_edge_error_max_pct", ("shape", "pieces_edge_error_max_pct"), max),
)


# a contact frame keeps its pairs when at least this share of them is kept (a pair or two of a patch's rim
# may lie past 2t where the target's surfaces curve otherwise)
FRAME_PAIRS_KEPT = 0.9


def groups_on_surface(V: np.ndarray, setup: MetricSetup) -> tuple[int, int]:
    """(held part-to-part groups, those of them touching): a group touches when one of its vertices lies
    within 2t of the surface of the part its pairs touch (any point of it, not only the one each pair touched)."""
    held = [g for g in setup.groups if g.held and len(g.pairs)]
    touching = 0
    for g in held:
        vertices = setup.recorded.pairs[g.pairs, 0]
        part = setup.labels[setup.recorded.faces[g.pairs[0], 0]]
        surface = setup.faces[setup.geo.face_part == part]
        d2, _, _ = igl.point_mesh_squared_distance(V[vertices], V, surface)
        touching += bool(np.sqrt(d2.min()) <= KEPT_FACTOR * setup.t)
    return len(held), touching


def contact_frames(per_frame: list[dict]) -> dict:
    """The frames whose source holds contact pairs (of those measured) and the share of them kept by pairs
    (FRAME_PAIRS_KEPT of them) and on the surface (every held group touching, groups_on_surface); None where
    there is none."""
    held = [f for f in per_frame if f.get("held_pairs")]
    if not held:
        return {"frames": 0, "kept_by_pairs": None, "kept_on_surface": None}
    return {"frames": len(held),
            "kept_by_pairs": float(np.mean([f["contacts_kept_fraction"] >= FRAME_PAIRS_KEPT for f in held])),
            "kept_on_surface": float(np.mean([f["held_groups_touching"] == f["held_groups"] for f in held]))}


def _get(d, path):
    for key in path:
        if d is None:
            return None
        d = d.get(key)
    return d


def frame_quality(source_rest, target_rest, faces, segmentation, source_frames, result_frames,
                  options: TransferOptions, frames: list[int] | None = None) -> list[dict]:
    """measure() of each result frame (or only ``frames``) against its source frame; options.ground numeric."""
    out = []
    for k in (range(len(result_frames)) if frames is None else frames):
        inputs = validate_inputs({"source_rest": (source_rest, faces), "source_pose": (source_frames[k], faces),
                                  "target_rest": (target_rest, faces)}, segmentation)
        V, setup = np.asarray(result_frames[k], np.float64), metric_setup(inputs, options)
        m = measure(V, setup)
        groups, touching = groups_on_surface(V, setup)
        out.append({"frame": int(k), **{name: _get(m, path) for name, path, _ in HEADLINES},
                    "held_pairs": m["contacts"]["pairs"], "held_groups": groups, "held_groups_touching": touching})
    return out


def summarise(per_frame: list[dict]) -> dict:
    """Mean over frames and the worst frame (index and value) of every headline figure."""
    summary = {}
    for name, _, worst in HEADLINES:
        values = [(f[name], f["frame"]) for f in per_frame if f.get(name) is not None]
        if not values:
            summary[name] = None
            continue
        value, frame = worst(values, key=lambda x: x[0])
        summary[name] = {"mean": float(np.mean([v for v, _ in values])), "worst": value, "worst_frame": frame}
    return summary


def temporal_quality(source_frames: np.ndarray, result_frames: np.ndarray, pinned: np.ndarray, up: str,
                     raw_frames: np.ndarray | None = None) -> dict:
    """Smoothness ratio (result / source second difference) and foot sliding (mm) of the pinned contacts."""
    u = up_vector(up)
    src, res = second_difference(source_frames), second_difference(result_frames)
    out = {"second_difference_source_mm": src * MM, "second_difference_result_mm": res * MM,
           "smoothness_ratio": res / src if src > 0 else None}
    planted = pinned.copy()
    # only where the source itself keeps the vertex in place (< 1 mm), the pin's intent
    src_drift = np.zeros(pinned.shape)
    for f in range(1, len(pinned)):
        d = source_frames[f] - source_frames[f - 1]
        d -= np.outer(d @ u, u)
        src_drift[f] = np.linalg.norm(d, axis=1)
    planted &= src_drift < 1e-3
    drift = pin_drift(result_frames, planted, u) * MM
    out["foot_sliding_mm"] = {"max": float(drift.max()) if len(drift) else 0.0,
                              "mean_over_pinned_frames": float(drift[planted.any(axis=1)].mean())
                              if planted.any() else 0.0,
                              "pinned_frames": int(planted.any(axis=1).sum()),
                              # (F,) the worst planted vertex's slide into each frame (0: none planted), for a
                              # per-frame chart (the studio page's timeline)
                              "per_frame": [round(float(d), 4) for d in drift]}
    if raw_frames is not None:
        out["second_difference_raw_mm"] = second_difference(raw_frames) * MM
        raw = pin_drift(raw_frames, planted, u) * MM
        out["foot_sliding_raw_mm"] = {"max": float(raw.max()) if len(raw) else 0.0,
                                      "mean_over_pinned_frames": float(raw[planted.any(axis=1)].mean())
                                      if planted.any() else 0.0}
    return out


def source_pins(source_frames: np.ndarray, options: TransferOptions, height: float) -> np.ndarray:
    """(F, n) bool: the source's ground contacts (within t of the numeric ``options.ground``) at a frame and the
    one before it, what a sequence solve pins: the vertices foot sliding is measured on."""
    if options.ground in ("auto", "none"):
        return np.zeros(source_frames.shape[:2], bool)
    t = options.contact_threshold_ratio * height
    on = np.stack([ground_contacts(f, up_vector(options.up), float(options.ground), t) for f in source_frames])
    pins = on & np.roll(on, 1, axis=0)
    pins[0] = False
    return pins


def sequence_quality(source_rest, target_rest, faces, segmentation, source_frames, result_frames,
                     options: TransferOptions, frames: list[int] | None = None) -> dict:
    """{"summary", "per_frame", "temporal", "contact_frames"} of delivered ``result_frames`` (F, n, 3) against their
    source frames: frame_quality of every frame (or only ``frames``), summarised, temporal_quality over the source's
    ground contacts (source_pins) and contact_frames; options.ground numeric."""
    per_frame = frame_quality(source_rest, target_rest, faces, segmentation, source_frames, result_frames, options,
                              frames)
    pins = source_pins(source_frames, options, character_height(np.asarray(source_rest), up_vector(options.up)))
    return {"summary": summarise(per_frame), "per_frame": per_frame,
            "temporal": temporal_quality(source_frames, result_frames, pins, options.up),
            "contact_frames": contact_frames(per_frame)}
