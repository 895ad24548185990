"""Quality of a retargeted sequence: the single-pose measures per frame, summarised, plus the temporal ones.

Per frame: solver.evaluation.metrics.measure against that frame's own source pose
(penetrations, contacts kept, shape), with the sequence's one ground.
Summary: mean over frames and the worst frame of each headline figure.
Temporal: smoothness (mean second difference of the vertex trajectories,
result against source) and foot sliding (horizontal motion of pinned ground
contacts from one frame to the next).
"""
import numpy as np

from solver.evaluation.metrics import MM, measure, metric_setup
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
        m = measure(np.asarray(result_frames[k], np.float64), metric_setup(inputs, options))
        out.append({"frame": int(k), **{name: _get(m, path) for name, path, _ in HEADLINES}})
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
    """{"summary", "per_frame", "temporal"} of delivered ``result_frames`` (F, n, 3) against their source frames:
    frame_quality of every frame (or only ``frames``), summarised, and temporal_quality over the source's ground
    contacts (source_pins); options.ground numeric."""
    per_frame = frame_quality(source_rest, target_rest, faces, segmentation, source_frames, result_frames, options,
                              frames)
    pins = source_pins(source_frames, options, character_height(np.asarray(source_rest), up_vector(options.up)))
    return {"summary": summarise(per_frame), "per_frame": per_frame,
            "temporal": temporal_quality(source_frames, result_frames, pins, options.up)}
