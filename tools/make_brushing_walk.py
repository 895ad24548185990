"""The bundled walk whose swinging hands brush the thighs (issue 32): examples/sequences/walk_brushing_thin_to_big.

    python tools/make_brushing_walk.py

Made from examples/sequences/walk_thin_to_big (anny's walk, thin onto big; anny itself is not needed): FRAMES of
its frames from START, each arm turned towards the body about the forward axis through its shoulder, by one angle per
side for the whole clip. The angle is the least over the frames of the angle that brings the hand within GAP of
its thigh: at the frame where the swinging hand passes its thigh nearest it brushes it (GAP away), and the frames
around come within the contact threshold t, so that every swing past the thigh holds a brief contact (a frame or
two), nowhere inside. The turn fades across the shoulder (solver.sequence.solve.seam_weights of the arm's parts),
so the surface stays smooth there. Writes sequence.npz, segmentation.json and case.json as tools/make_sequences.py.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import brentq
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.io.sequences import encode_frame_deltas, load_sequence_case  # noqa: E402
from solver.segmentation import load_segmentation  # noqa: E402
from solver.sequence.solve import seam_weights  # noqa: E402
from solver.units import character_height, up_vector  # noqa: E402

BASE = ROOT / "examples" / "sequences" / "walk_thin_to_big"
OUT = ROOT / "examples" / "sequences" / "walk_brushing_thin_to_big"
FRAMES = 20
START = 0            # the left hand passes its thigh at frame 0, the right at 15 (the left's pass at 30 goes by it)
GAP = 0.002          # metres: the nearest hand vertex's distance to its thigh at the closest pass
MAX_TURN_DEG = 45.0  # an arm that needs more never brushes its thigh in that frame
SCAN_STEP_DEG = 0.5
UP = "y"


def shoulder(V: np.ndarray, labels: np.ndarray, faces: np.ndarray, arm: int, body: int) -> np.ndarray:
    """(3,) centroid of the upper arm's vertices on an edge to the chest: the pivot of the arm's turn."""
    e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a, b = labels[e[:, 0]], labels[e[:, 1]]
    on_seam = np.unique(np.r_[e[(a == arm) & (b == body), 0], e[(b == arm) & (a == body), 1]])
    return V[on_seam].mean(axis=0)


def turned(V: np.ndarray, weight: np.ndarray, pivot: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """V (n, 3) turned about ``axis`` through ``pivot`` by ``degrees`` times each vertex's weight (n,)."""
    R = Rotation.from_rotvec(np.outer(weight * np.radians(degrees), axis)).as_matrix()
    return pivot + np.einsum("nij,nj->ni", R, V - pivot)


def main() -> None:
    case = load_sequence_case(BASE)
    seg = load_segmentation(case.segmentation, len(case.source_rest), case.faces)
    labels, parts, faces = seg.labels, list(seg.parts), case.faces
    frames = case.frames[START:START + FRAMES].copy()
    up = up_vector(UP)
    travel = (frames[-1] - frames[0]).mean(axis=0)
    forward = travel - up * (travel @ up)
    forward /= np.linalg.norm(forward)
    W = seam_weights(faces, labels, len(parts))
    t = 0.005 * character_height(case.source_rest, up)  # TransferOptions' default contact threshold
    turns, contact_frames = {}, {}
    for side in "lr":
        arm = [parts.index(f"{p}_{side}") for p in ("upper_arm", "forearm", "hand")]
        hand, thigh = labels == parts.index(f"hand_{side}"), labels == parts.index(f"thigh_{side}")
        weight = W[:, arm].sum(axis=1)
        pivots = [shoulder(V, labels, faces, arm[0], parts.index("chest")) for V in frames]
        # towards the body: the turn that takes the hand towards the body's middle
        lateral = frames[0][hand].mean(axis=0) - frames[0].mean(axis=0)
        axis = -forward if (np.cross(forward, frames[0][hand].mean(axis=0) - pivots[0]) @ lateral) > 0 else forward

        def gap(k: int, degrees: float) -> float:
            V = turned(frames[k], weight, pivots[k], axis, degrees)
            return float(cKDTree(V[thigh]).query(V[hand])[0].min())
        def reach(k: int) -> float:
            """The least turn that brings frame k's hand within GAP of its thigh (inf: none up to MAX_TURN_DEG):
            the first step of a scan that comes within it, refined (further on the hand passes into the thigh)."""
            steps = np.arange(0.0, MAX_TURN_DEG, SCAN_STEP_DEG)
            for a in steps[1:]:
                if gap(k, a) < GAP:
                    return brentq(lambda x: gap(k, x) - GAP, a - SCAN_STEP_DEG, a, xtol=1e-3)
            return np.inf
        turns[side] = min(reach(k) for k in range(FRAMES))
        for k in range(FRAMES):
            frames[k] = turned(frames[k], weight, pivots[k], axis, turns[side])
        near = [int((cKDTree(V[thigh]).query(V[hand])[0] < t).sum()) for V in frames]
        contact_frames[side] = {str(k): c for k, c in enumerate(near) if c}
    first, deltas = encode_frame_deltas(frames)
    OUT.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT / "sequence.npz", first_frame=first, frame_deltas=deltas, faces=faces.astype(np.int32),
                        source_rest=case.source_rest.astype(np.float32),
                        target_rest=case.target_rest.astype(np.float32), fps=np.float64(case.fps))
    info = {**case.info, "name": OUT.name, "frames": FRAMES,
            "description": f"The walk thin to big ({FRAMES} frames at {case.fps:g} fps) with each arm turned "
                           "towards the body so that its swinging hand brushes its thigh for a frame or two a "
                           "swing: a brief contact the temporal filter must keep (issue 32).",
            "intended_contacts": [["hand_l", "thigh_l"], ["hand_r", "thigh_r"]],
            "measured_contacts": {"arm_turn_deg": {s: round(a, 3) for s, a in turns.items()},
                                  "hand_vertices_within_t_by_frame": contact_frames},
            "made_by": f"tools/make_brushing_walk.py from walk_thin_to_big, its frames {START}-{START + FRAMES - 1}"}
    info.pop("travel_m", None)
    (OUT / "segmentation.json").write_text((BASE / "segmentation.json").read_text())
    (OUT / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    print(json.dumps(info["measured_contacts"]))


if __name__ == "__main__":
    main()
