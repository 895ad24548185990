"""Generate the bundled pose sequences under ``examples/sequences/`` from the ``anny`` body model.

Usage (needs the ``fixtures`` extra, as tools/make_examples.py, whose body, rig,
skinning and segmentation helpers this script imports)::

    python tools/make_sequences.py              # every sequence
    python tools/make_sequences.py walk_thin_to_big

anny ships no animation data, so the motions are procedural, on anny's rig
(angles in degrees, rotation vectors per bone as in make_examples.bone_transforms):

* ``walk``: a walk cycle of period 1 s at 30 fps, 36 frames. Phase φ = 2π t;
  left leg φ, right leg φ + π: hip flexion −A cos φ (A = 20), knee
  5 + K max(0, −sin φ) (K = 55, flexed in the swing only), ankle −(hip + knee)
  so each foot stays flat; arms 20 deg below the A-pose swinging ±15 deg
  opposite to their leg, elbows 15 deg, the chest counter-rotating ±4 deg.
  The stance foot is the lower of the two (in the frame posed without root
  motion): late in the swing the straightening leg reaches lower than the
  trailing one, which is where it lands. The root is translated so the stance
  foot does not move horizontally from the previous frame and its lowest
  point is on y = 0: the stance foot is planted (up to the skinning's blend at
  the ankle), the body moves forward ~1 m a cycle.
* ``hands_on_hips``: both palms on the hips (make_examples.tune_hands_on_hips,
  tuned on each source body), 36 frames at 30 fps: a lateral weight shift
  of ±4 cm over the whole clip with two small knee bends (10 deg), legs
  abducted/adducted and ankles rolled so both feet stay flat and planted.
  The hands ride with the pelvis, so their contacts hold in every frame.

Each goes thin → big and big → thin (the bodies in specs()).

A sequence folder holds
  sequence.npz       first_frame float32 (n, 3) and frame_deltas float16 (F-1, n, 3):
                     frame k = frame k-1 + delta k, each delta taken against the
                     decoded previous frame (error ≤ 0.02 mm); faces int32 (m, 3),
                     source_rest, target_rest float32 (n, 3), fps; metres, Y up.
                     solver.io.sequences.read_sequence / load_sequence_case read it.
  segmentation.json  the 17-part segmentation (as examples/*/);
  case.json          name, description, fps, frames, up, ground, bodies, motion.
float32 frames would take 5.3 MB for 36 frames (compressed); the float16
deltas take 1.3-2.2 MB.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import make_examples as mx  # noqa: E402  (owned by the examples generator: imported, not edited)
from solver.io.sequences import encode_frame_deltas  # noqa: E402

OUT_DIR = ROOT / "examples" / "sequences"
FPS = 30.0
FRAMES = 36


def foot_vertices(ctx: mx.Context, side: str) -> np.ndarray:
    return ctx.part(f"foot_{side.lower()}")


def posed(ctx: mx.Context, body: mx.Body, pose: dict) -> np.ndarray:
    with torch.no_grad():
        return mx.pose_body(ctx.model, body, pose).numpy()


def planted(ctx: mx.Context, body: mx.Body, poses: list[dict], stance: list[list[str]] | None) -> np.ndarray:
    """(F, n, 3) frames of ``poses`` with root translations keeping the stance feet planted.

    stance[k]: the feet ('L', 'R') on the ground in frame k (None: the lower foot of each frame). Horizontally, the
    root moves so the mean of the stance feet's centroids does not move from
    frame k-1 to k (both poses evaluated with the frame-k stance); vertically,
    the stance feet's lowest point is put on y = 0.
    """
    local = [posed(ctx, body, p) for p in poses]
    offset = np.zeros(3)
    frames = []
    if stance is None:
        stance = [["L"] if V[foot_vertices(ctx, "L"), 1].min() <= V[foot_vertices(ctx, "R"), 1].min() else ["R"]
                  for V in local]
    for k, V in enumerate(local):
        feet = np.concatenate([foot_vertices(ctx, s) for s in stance[k]])
        if k:
            before = local[k - 1][feet].mean(0)
            now = V[feet].mean(0)
            offset[[0, 2]] += (before - now)[[0, 2]]
        offset[1] = -V[feet, 1].min()
        frames.append(V + offset)
    return np.stack(frames)


def walk_poses(n_frames: int, fps: float, period: float = 1.0) -> tuple[list[dict], None]:
    A, K, S = 20.0, 55.0, 15.0
    poses = []
    for k in range(n_frames):
        phi = 2 * np.pi * (k / fps) / period
        pose = {}
        for side, ph in (("L", phi), ("R", phi + np.pi)):
            hip = -A * np.cos(ph)
            knee = 5.0 + K * max(0.0, -np.sin(ph))
            pose[f"upperleg01.{side}"] = [hip, 0.0, 0.0]
            pose[f"lowerleg01.{side}"] = [knee, 0.0, 0.0]
            pose[f"foot.{side}"] = [-(hip + knee), 0.0, 0.0]
            arm = S * np.cos(ph)  # opposite to the leg: leg forward (hip < 0), arm back (> 0)
            sign = 1.0 if side == "L" else -1.0
            pose[f"upperarm01.{side}"] = [arm, 0.0, -20.0 * sign]
            pose[f"lowerarm01.{side}"] = [-15.0, 0.0, 0.0]
        pose["spine02"] = [0.0, 4.0 * np.cos(phi), 0.0]
        poses.append({b: [round(float(x), 4) for x in v] for b, v in pose.items()})
    return poses, None


def sway_poses(base: dict, n_frames: int, fps: float, leg_length: float) -> tuple[list[dict], list[list[str]]]:
    duration = n_frames / fps
    poses = []
    for k in range(n_frames):
        t = k / fps
        dx = 0.04 * np.sin(2 * np.pi * t / duration)
        bend = 10.0 * 0.5 * (1 - np.cos(4 * np.pi * t / duration))
        roll = np.degrees(np.arctan2(dx, leg_length))
        pose = dict(base)
        for side in ("L", "R"):
            prev = base.get(f"upperleg01.{side}", [0.0, 0.0, 0.0])
            # pelvis to the left (+x) = legs tilted so the feet stay: rotation about z, foot rolled back flat
            pose[f"upperleg01.{side}"] = [prev[0] - bend / 2, prev[1], prev[2] - roll]
            pose[f"lowerleg01.{side}"] = [bend, 0.0, 0.0]
            pose[f"foot.{side}"] = [-bend / 2, 0.0, roll]
        poses.append({b: [round(float(x), 4) for x in v] for b, v in pose.items()})
    return poses, [["L", "R"]] * n_frames


@dataclass
class SequenceSpec:
    name: str
    description: str
    motion: str
    source: dict
    target: dict
    intended_contacts: list


def specs() -> list[SequenceSpec]:
    # The bodies the committed walks were made with (examples/sequences/walk_*/case.json)
    walk_thin = {"gender": 0.9, "age": 0.6, "muscle": 0.3, "weight": 0.0, "height": 0.5, "proportions": 0.5}
    walk_big = {"gender": 0.1, "age": 0.85, "muscle": 0.4, "weight": 1.0, "height": 0.45, "proportions": 0.5}
    hips_thin = {"gender": 0.0, "age": 0.6, "muscle": 0.35, "weight": 0.05, "height": 0.55, "proportions": 0.5}
    hips_big = {"gender": 1.0, "age": 0.9, "muscle": 0.3, "weight": 1.0, "height": 0.35, "proportions": 0.5}
    out = []
    for direction, (src, tgt) in {"thin_to_big": (walk_thin, walk_big), "big_to_thin": (walk_big, walk_thin)}.items():
        out.append(SequenceSpec(f"walk_{direction}", f"Walk cycle, {direction.replace('_', ' ')}: feet planted "
                                "alternately, arms swinging; 36 frames at 30 fps.", "walk", src, tgt, []))
    for direction, (src, tgt) in {"thin_to_big": (hips_thin, hips_big), "big_to_thin": (hips_big, hips_thin)}.items():
        out.append(SequenceSpec(f"hands_on_hips_sway_{direction}",
                                f"Hands on the hips, weight shifting side to side with two small knee bends, "
                                f"{direction.replace('_', ' ')}; both feet planted; 36 frames at 30 fps.",
                                "hands_on_hips", src, tgt, [["hand_l", "hips"], ["hand_r", "hips"]]))
    return out


def build(ctx: mx.Context, spec: SequenceSpec, seg: dict, out_root: Path) -> dict:
    t0 = time.time()
    src, tgt = mx.make_body(ctx.model, spec.source), mx.make_body(ctx.model, spec.target)
    if spec.motion == "walk":
        poses, stance = walk_poses(FRAMES, FPS)
        base = {}
    else:
        base = mx.tune_hands_on_hips(ctx, src, mx.mirrored({"upperleg01.L": [0.0, 0.0, 1.0]}))
        poses, stance = sway_poses(base, FRAMES, FPS, leg_length=src.hip_height)
    frames = planted(ctx, src, poses, stance).astype(np.float64)
    first, deltas = encode_frame_deltas(frames)
    folder = out_root / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(folder / "sequence.npz", first_frame=first, frame_deltas=deltas,
                        faces=ctx.faces.astype(np.int32), source_rest=src.rest.numpy().astype(np.float32),
                        target_rest=tgt.rest.numpy().astype(np.float32), fps=np.float64(FPS))
    lowest = frames[:, :, 1].min(axis=1)
    contacts = {}
    for a, b in spec.intended_contacts:
        ia, ib = mx.PARTS.index(a), mx.PARTS.index(b)
        d = [mx.pair_measure(frames[k], ctx.faces, ctx.labels, ia, ib) for k in (0, len(frames) // 2, len(frames) - 1)]
        contacts[f"{a}-{b}"] = {"distance_first_mid_last": [round(x[0], 4) for x in d],
                                "penetration_first_mid_last": [round(x[1], 4) for x in d]}
    info = {"name": spec.name, "description": spec.description, "fps": FPS, "frames": len(frames),
            "up": "y", "ground": "auto", "motion": spec.motion, "intended_contacts": spec.intended_contacts,
            "measured_contacts": contacts,
            "lowest_point_m": {"min": round(float(lowest.min()), 4), "max": round(float(lowest.max()), 4)},
            "travel_m": round(float(np.linalg.norm((frames[-1] - frames[0]).mean(0)[[0, 2]])), 3),
            "source": mx.body_info(src), "target": mx.body_info(tgt),
            "pose": {"base_rotations": base, "first_frame_rotations": poses[0],
                     "convention": "see tools/make_sequences.py and tools/make_examples.py"},
            "file": {"sequence.npz": "first_frame + cumulative float16 frame_deltas; faces, source_rest, "
                                     "target_rest, fps (solver.io.sequences.load_sequence_case)"}}
    (folder / "segmentation.json").write_text(json.dumps(seg))
    (folder / "case.json").write_text(json.dumps(info, indent=1) + "\n")
    size = (folder / "sequence.npz").stat().st_size
    print(f"{spec.name}: {len(frames)} frames, {size / 1e6:.2f} MB, {time.time() - t0:.1f} s, contacts {contacts}")
    return info


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="sequence names (default: all)")
    parser.add_argument("--out", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    model = mx.load_model()
    faces = model.faces.numpy().astype(np.int64)
    template = mx.make_body(model, {})
    seg = mx.segment(model, template.rest.numpy(), faces)
    ctx = mx.Context(model, faces, np.asarray(seg["labels"]))
    for spec in specs():
        if not args.names or spec.name in args.names:
            build(ctx, spec, seg, args.out)


if __name__ == "__main__":
    main()
