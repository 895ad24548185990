"""The studio-like characters' benchmark: the bundled Mixamo-style animation (examples/studio/) retargeted both
ways through the command line's whole run, beside a plain bone retarget of the same motion.

    python -m bench.studio [--out bench/out]     (python -m bench.run runs it too, after the bundled cases)

Per direction, in one process: the whole run (reading, welding, segmenting, solving, filtering, writing the GLB)
timed, then the frames as delivered measured every frame (solver.sequence.metrics: inside another part,
contacts kept, ground, edge error, rigid pieces' stretch; temporal: smoothness, foot sliding) and the right
hand's gap to the torso on the frames where the source's lies on it. The baseline, a plain bone retarget as
an engine's retargeter makes it between two skeletons of the same names: the source animation's local joint
rotations copied onto the target's joints, the root's translation scaled by the ratio of the hips' heights,
the target skinned by its own weights; measured the same way. Writes <out>/studio.md and <out>/studio.json and
a picture of frame 20 of each method (<out>/studio_<direction>.png). Then the whole run of anny's A-posed walk
(examples/skinned, 24 frames) onto the T-posed big character: another mesh, the fit included.
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import cli
from bench.render import render_views
from solver.io.gltf_scene import local_trs
from solver.io.sequences import read_sequence
from solver.io.skinning import (animated_source, animated_trs, animation_index, animation_times, read_skinned,
                                skin_frames, skinning_matrices)
from solver.options import TransferOptions
from solver.sequence.metrics import sequence_quality

ROOT = Path(__file__).resolve().parents[1]
STUDIO = ROOT / "examples" / "studio" / "hand_on_hip_knee_bend"
DIRECTIONS = {"thin_to_big": ("character.glb", "target.glb", "HandOnHip"),
              "big_to_thin": ("target.glb", "character.glb", "HandOnHip")}
PICTURE_FRAME = 20


def bone_retarget(source: Path, target: Path, animation: str) -> np.ndarray:
    """(F, n, 3) frames of ``target`` (its welded vertices) driven by ``source``'s animation: local joint
    rotations copied by joint name, the root's translation scaled by the hips' heights, linear blend skinning."""
    src = read_skinned(source.read_bytes(), source.name)
    tgt = read_skinned(target.read_bytes(), target.name)
    index = animation_index(src.doc, animation)
    times = animation_times(src, None, index)
    moving = animated_trs(src, times, index)
    rest = [local_trs(node) for node in tgt.doc.gltf.nodes]
    trs = [[np.tile(x, (len(times), 1)) for x in slot] for slot in rest]
    by_name = {src.doc.gltf.nodes[n].name: int(n) for n in src.joint_nodes}
    for node in tgt.joint_nodes:
        theirs = by_name.get(tgt.doc.gltf.nodes[node].name)
        if theirs is not None:
            trs[node][1] = moving[theirs][1]
    root_src, root_tgt = int(src.joint_nodes[src.joint_parents < 0][0]), int(tgt.joint_nodes[tgt.joint_parents < 0][0])
    scale = rest[root_tgt][0][1] / moving[root_src][0][0, 1]
    trs[root_tgt][0] = moving[root_src][0] * scale
    return skin_frames(tgt, skinning_matrices(tgt, trs))


def hand_gaps(source, frames: np.ndarray) -> tuple[list[int], list[float]]:
    """(the frames where the source's right hand lies on its torso (< 5 mm), the result's gap there in mm)."""
    parts, labels = source.segmentation.parts, np.asarray(source.segmentation.labels)
    hand, torso = labels == parts.index("hand_r"), np.isin(labels, [parts.index("hips"), parts.index("belly")])

    def gap(V):
        return float(cKDTree(V[torso]).query(V[hand])[0].min())
    touching = [k for k in range(len(frames)) if gap(source.frames.frames[k]) < 0.005]
    return touching, [gap(frames[k]) * 1000 for k in touching]


def measured(source, target_rest: np.ndarray, frames: np.ndarray) -> dict:
    """sequence_quality of every frame, and the hand's gap (hand_gaps)."""
    options = TransferOptions(up="y", ground=float(source.frames.frames[:, :, 1].min()))
    quality = sequence_quality(source.rest, target_rest, source.faces, source.segmentation.to_json(),
                               source.frames.frames, frames, options)
    touching, gaps = hand_gaps(source, frames)
    return {"summary": quality["summary"], "temporal": quality["temporal"],
            "hand_gap_mm": {"frames": len(touching), "max": max(gaps) if gaps else None,
                            "mean": float(np.mean(gaps)) if gaps else None}}


def run_direction(name: str, out: Path) -> dict:
    source_file, target_file, animation = DIRECTIONS[name]
    source = animated_source((STUDIO / source_file).read_bytes(), source_file, animation=animation)
    target = read_skinned((STUDIO / target_file).read_bytes(), target_file)
    result_path = out / f"studio_{name}.glb"
    tic = time.perf_counter()
    rc = cli.main(["run", "--source-animated", str(STUDIO / source_file), "--animation", animation,
                   "--target-rest", str(STUDIO / target_file), "--out", str(result_path), "--quiet"])
    seconds = time.perf_counter() - tic
    assert rc == 0, rc
    ours = read_sequence(result_path).frames[:, source.skinned.weld.first]
    bones = bone_retarget(STUDIO / source_file, STUDIO / target_file, animation)
    rows = {"shape-transfer": measured(source, target.rest, ours),
            "bone retarget": measured(source, target.rest, bones)}
    rows["shape-transfer"]["seconds"] = seconds
    k = PICTURE_FRAME
    render_views([{"vertices": source.frames.frames[k], "faces": source.faces, "title": f"source frame {k}"},
                  {"vertices": ours[k], "faces": source.faces, "title": "shape-transfer"},
                  {"vertices": bones[k], "faces": source.faces, "title": "bone retarget"}],
                 out / f"studio_{name}.png", title=name, dpi=90, panel_size=3.0)
    return rows


def another_mesh(out: Path) -> dict:
    """The whole run of anny's A-posed skinned walk at 20 fps (24 frames) onto the big studio character: another
    mesh (seams, armour), another rest pose (T) and skeleton, the fit and its un-posing included."""
    walk = ROOT / "examples" / "skinned" / "walk_thin_to_big" / "character.glb"
    report = out / "studio_walk_onto_t_pose.json"
    tic = time.perf_counter()
    rc = cli.main(["run", "--source-animated", str(walk), "--target-rest", str(STUDIO / "target.glb"), "--fps", "20",
                   "--out", str(out / "studio_walk_onto_t_pose.glb"), "--report", str(report), "--quiet"])
    seconds = time.perf_counter() - tic
    assert rc == 0, rc
    rep = json.loads(report.read_text())
    return {"seconds": seconds, "frames": rep["frames"], "fit_seconds": rep["target_fit"]["seconds"],
            "fit": {k: rep["target_fit"][k] for k in ("mean", "max", "fraction_beyond_threshold", "largest_turn_deg",
                                                      "rest_pose_turned")},
            "summary": rep["quality"]["summary"], "temporal": rep["temporal"]}


def table(results: dict) -> str:
    head = ("| direction | method | whole run s | inside (worst) | deepest mm | contacts kept mean/worst | "
            "ground kept | pieces' edge % max | edge % mean | hand gap mm max (frames) | smoothness | foot slide mm |")
    lines = [head, "|" + "---|" * 12]
    for direction, rows in results.items():
        for method, r in rows.items():
            s, t, h = r["summary"], r["temporal"], r["hand_gap_mm"]
            c = s["contacts_kept_fraction"]
            lines.append(
                f"| {direction} | {method} | {r.get('seconds', float('nan')):.1f} | "
                f"{s['penetrating_vertices']['worst']} | {s['penetration_max_depth_mm']['worst']:.2f} | "
                f"{c['mean']:.2f}/{c['worst']:.2f} | {s['ground_kept_fraction']['worst']:.2f} | "
                f"{s['pieces_edge_error_max_pct']['worst']:.2g} | {s['edge_error_mean_pct']['mean']:.2f} | "
                f"{h['max']:.1f} ({h['frames']}) | {t['smoothness_ratio']:.2f} | {t['foot_sliding_mm']['max']:.1f} |")
    return "\n".join(lines)


def studio_runs(out: Path) -> dict:
    """Both directions beside the bone retarget, and the A-posed walk onto the T-posed character: what
    <out>/studio.json holds."""
    return {**{name: run_direction(name, out) for name in DIRECTIONS}, "walk_onto_t_pose": another_mesh(out)}


def studio_markdown(runs: dict) -> str:
    """The table of both directions and the walk's line, as docs/benchmark.md shows them."""
    walk = runs["walk_onto_t_pose"]
    s = walk["summary"]
    return table({name: runs[name] for name in DIRECTIONS}) + (
        f"\n\nanny's A-posed walk, {walk['frames']} frames, onto the T-posed big character (another mesh): whole run "
        f"{walk['seconds']:.1f} s (the fit {walk['fit_seconds']:.1f} s, turned back from "
        f"{walk['fit']['rest_pose_turned']['deg']:.0f} degrees at {walk['fit']['rest_pose_turned']['part']}), "
        f"deepest vertex inside {s['penetration_max_depth_mm']['worst']:.2f} mm, edge error "
        f"{s['edge_error_mean_pct']['mean']:.2f} %, smoothness {walk['temporal']['smoothness_ratio']:.2f}, "
        f"foot sliding {walk['temporal']['foot_sliding_mm']['max']:.1f} mm")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = studio_runs(args.out)
    (args.out / "studio.json").write_text(json.dumps(runs, indent=1, default=float))
    text = studio_markdown(runs)
    (args.out / "studio.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
