"""The result on the target's own skeleton (solver.rig): size, time and fidelity against vertex animation.

    python -m bench.rig_out [--out bench/out]

The bundled studio animation (examples/studio/, thin onto big: the big character is skinned, 52 joints)
through the command line's whole run three times in one process: as vertex animation (--rig-out vertex, the
baseline: one morph target a frame), and on the target's skeleton (--rig-out skeletal) at the clip's 24 frames
and resampled to 60 fps (58 frames). Per run: the GLB's bytes, the skeletal result's report (joint fit per
frame, corrective shapes and the vertices they move, the skinned and the delivered distance to the solved
frames), the quality of the frames as delivered (inside another part, ground, contacts kept, rigid pieces'
stretch, foot sliding); and the bytes of the same delivered frames as vertex animation (the size ratio).
Writes <out>/rig_out.md, <out>/rig_out.json and <out>/rig_out.png: frames 12 and 20 as solved, as the fitted
skeleton alone skins them, and as delivered (skeleton and correctives), coloured by the distance to the solved
surface (white 0, red 5 mm or more).
"""
import argparse
import json
from pathlib import Path

import numpy as np

import cli
from bench.render import render_views
from solver.io.sequences import animated_glb, read_sequence
from solver.io.skinning import read_skinned, skin_frames, skinning_matrices
from solver.rig.joint_fit import fit_joints

ROOT = Path(__file__).resolve().parents[1]
STUDIO = ROOT / "examples" / "studio" / "hand_on_hip_knee_bend"
RUNS = {"vertex, 24 frames": ("vertex", None), "skeletal, 24 frames": ("skeletal", None),
        "skeletal, 58 frames (60 fps)": ("skeletal", 60)}
PICTURE_FRAMES = (12, 20)
RED_MM = 5.0


def whole_run(out: Path, name: str, rig_out: str, fps: float | None) -> dict:
    """One command-line run thin onto big: its result's bytes, report and delivered frames."""
    stem = name.split(",")[0] + ("" if fps is None else f"_{fps:g}")
    result, report = out / f"rig_out_{stem}.glb", out / f"rig_out_{stem}.json"
    (out / "rig_out_seq.json").write_text(json.dumps({"quality_every": 4}))
    args = ["run", "--source-animated", str(STUDIO / "character.glb"), "--target-rest", str(STUDIO / "target.glb"),
            "--rig-out", rig_out, "--sequence-options", str(out / "rig_out_seq.json"), "--out", str(result),
            "--report", str(report), "--quiet"] + ([] if fps is None else ["--fps", str(fps)])
    assert cli.main(args) == 0
    frames = read_sequence(result)
    rep = json.loads(report.read_text())
    vertex_bytes = len(animated_glb(frames.frames, frames.faces, frames.fps))
    return {"bytes": result.stat().st_size, "vertex_bytes_of_the_same_frames": vertex_bytes,
            "frames": len(frames.frames), "seconds": rep["seconds"], "rig": rep["rig"],
            "quality": rep["quality"]["summary"], "temporal": rep["temporal"], "delivered": frames.frames}


def picture(out: Path, solved: np.ndarray, delivered: np.ndarray) -> None:
    """Frames as solved, as the fitted skeleton alone gives them, and as delivered, coloured by the gap."""
    skinned = read_skinned((STUDIO / "target.glb").read_bytes(), "target.glb")
    welded = skinned.weld.welded(solved)
    fit = fit_joints(skinned, welded[list(PICTURE_FRAMES)])
    plain = skinned.weld.unwelded(skin_frames(skinned, skinning_matrices(skinned, fit.trs)))
    faces = skinned.weld.file_faces
    panels = []
    for i, k in enumerate(PICTURE_FRAMES):
        for title, V in (("solved", solved[k]), ("skeleton alone", plain[i]), ("delivered", delivered[k])):
            gap = np.clip(np.linalg.norm(V - solved[k], axis=1) * 1000 / RED_MM, 0, 1)[:, None]
            colours = (1 - gap) * np.array([0.95, 0.95, 0.95]) + gap * np.array([0.85, 0.1, 0.1])
            panels.append({"vertices": V, "faces": faces, "title": f"frame {k}: {title}", "vertex_colors": colours})
    render_views(panels, out / "rig_out.png", title="thin onto big, on the big character's skeleton", dpi=80,
                 panel_size=2.4)


def table(results: dict) -> str:
    lines = ["| run | frames | GLB MB | same frames as vertex GLB MB | ratio | joint fit ms/frame | correctives "
             "(vertices) | skinned mm mean/max | delivered mm mean/max | deepest inside mm | below ground | "
             "contacts kept mean | pieces' edge % | foot slide mm |", "|" + "---|" * 14]
    for name, r in results.items():
        rig, q = r["rig"], r["quality"]
        rig_cells = ("- | - | - | -" if rig is None else
                     f"{rig['fit_ms_per_frame']:.0f} | {rig['correctives']} ({rig['corrective_vertices']}) | "
                     f"{rig['skeletal_mean_mm']:.2f}/{rig['skeletal_max_mm']:.1f} | "
                     f"{rig['delivered_mean_mm']:.2f}/{rig['delivered_max_mm']:.2f}")
        lines.append(f"| {name} | {r['frames']} | {r['bytes'] / 1e6:.2f} | {r['vertex_bytes_of_the_same_frames'] / 1e6:.2f}"
                     f" | {r['bytes'] / r['vertex_bytes_of_the_same_frames']:.2f} | {rig_cells} | "
                     f"{q['penetration_max_depth_mm']['worst']:.2f} | {q['below_ground_vertices']['worst']} | "
                     f"{q['contacts_kept_fraction']['mean']:.2f} | {q['pieces_edge_error_max_pct']['worst']:.3f} | "
                     f"{r['temporal']['foot_sliding_mm']['max']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = {name: whole_run(args.out, name, *run) for name, run in RUNS.items()}
    picture(args.out, results["vertex, 24 frames"]["delivered"], results["skeletal, 24 frames"]["delivered"])
    for r in results.values():
        del r["delivered"]
    (args.out / "rig_out.json").write_text(json.dumps(results, indent=1, default=float))
    text = table(results)
    (args.out / "rig_out.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
