"""``evaluate``: quality measures of a result on a bundled case, beside every baseline."""
import argparse
import json
from pathlib import Path

import numpy as np

from solver.io.cases import case_inputs, case_options, load_case
from solver.solve.deformation_transfer import deformation_transfer
from solver.io.meshes import read_mesh, write_bytes_atomic
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.errors import InputError
from solver.io.validate import check_same_template
from solver.options import TransferOptions

# (column title, how to read it from an evaluate_case report)
COLUMNS = (
    ("inside", "vertices inside a non-adjacent part"),
    ("max mm", "their deepest point"),
    ("adj", "vertices inside an adjacent part, off the seam"),
    ("below", "vertices below the ground"),
    ("pairs kept", "source contact pairs within 2t"),
    ("ground kept", "source ground contacts within 2t"),
    ("edge % mean/p95", "relative edge-length error against target_rest"),
    ("vol % mean/max", "per-part volume error against target_rest"),
    ("pose mm mean/max", "vertex error against the ground truth"),
    ("off-chain ° max/mean", "turn of the parts on no contact chain against the naive transfer"),
    ("head/feet mm", "head and feet shift against the naive transfer, root parts aligned"),
    ("stance", "distance between the feet over the naive transfer's"),
)


def _fraction(kept: int, total: int) -> str:
    return f"{kept}/{total} ({kept / total:.0%})" if total else "-"


def summary_row(report: dict) -> list[str]:
    """The COLUMNS cells of one evaluate_case report."""
    pen, con, shape, pose = report["penetration"], report["contacts"], report["shape"], report["pose"]
    below = pen["below_ground"]
    return [str(pen["non_adjacent"]["vertices"]), f"{pen['non_adjacent']['max_depth_mm']:.1f}",
            str(pen["adjacent_off_seam"]["vertices"]), "-" if below is None else str(below["vertices"]),
            _fraction(con["pairs_kept"], con["pairs"]), _fraction(con["ground_kept"], con["ground"]),
            f"{shape['edge_error_mean_pct']:.2f}/{shape['edge_error_p95_pct']:.1f}",
            f"{shape['volume_error_mean_pct']:.2f}/{shape['volume_error_max_pct']:.1f}",
            "-" if pose is None else f"{pose['error_mean_mm']:.1f}/{pose['error_max_mm']:.1f}",
            *_naturalness_cells(report.get("naturalness"))]


def _naturalness_cells(nat: dict | None) -> list[str]:
    if nat is None:
        return ["-", "-", "-"]
    shifts = "/".join("-" if nat[k] is None else f"{nat[k]:.0f}" for k in ("head_shift_mm", "feet_shift_mm"))
    return [f"{nat['off_chain_max_deg']:.1f}/{nat['off_chain_mean_deg']:.1f}", shifts,
            "-" if nat["stance_ratio"] is None else f"{nat['stance_ratio']:.2f}"]


def format_table(header: list[str], rows: list[list[str]], markdown: bool = False) -> str:
    """Rows of cells under ``header`` as aligned plain text, or as a Markdown table."""
    if markdown:
        lines = [header, ["---"] * len(header), *rows]
        return "\n".join("| " + " | ".join(r) + " |" for r in lines)
    widths = [max(len(r[c]) for r in [header, *rows]) for c in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in [header, *rows])


def baselines(case) -> dict[str, np.ndarray]:
    """The baselines' vertices on ``case``: untouched source pose, naive skeletal transfer, deformation transfer."""
    out = {"source_pose": case.meshes["source_pose"]}
    if "target_pose_naive" in case.meshes:
        out["naive"] = case.meshes["target_pose_naive"]
    out["deformation_transfer"] = deformation_transfer(case_inputs(case))
    return out


def register(sub) -> None:
    legend = "\n".join(f"  {title}: {meaning}" for title, meaning in COLUMNS)
    ev = sub.add_parser("evaluate", help="quality measures of a result on a bundled case, beside the baselines",
                        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=f"columns:\n{legend}")
    ev.add_argument("paths", nargs="+", type=Path, metavar="[CASE_DIR] RESULT",
                    help="a bundled example folder and its result mesh (.ply, .obj, .glb, same vertex order); or "
                         "an animated result (.glb, .npz, .zip) alone, with --source-animated and --target-rest")
    ev.add_argument("--source-animated", type=Path, help="the skinned, animated source the result was made from")
    ev.add_argument("--target-rest", type=Path, help="its target: the source's layout (its template, or the same "
                                                     "file layout split along its seams)")
    ev.add_argument("--mesh", help="with --source-animated: the character, where the file holds several")
    ev.add_argument("--animation", help="with --source-animated: the animation the result retargets")
    ev.add_argument("--fps", type=float, help="with --source-animated: the rate it was sampled at")
    ev.add_argument("--json", type=Path, help="write every measure of every method here")
    ev.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    if args.source_animated is not None:
        if len(args.paths) != 1:
            raise InputError("command line", "with --source-animated give the result alone, not a case folder")
        return evaluate_animated(args)
    if len(args.paths) != 2:
        raise InputError("command line", "give a bundled case folder and its result, or --source-animated, "
                                         "--target-rest and the result")
    args.case_dir, args.result = args.paths
    case = load_case(args.case_dir)
    V, F = read_mesh(args.result)
    check_same_template({"case.npz": (case.meshes["source_pose"], case.faces), args.result.name: (V, F)})
    options = case_options(case)
    setup = metric_setup(case_inputs(case), options)  # shared: the case's part of every measure
    methods = {"result": V, **baselines(case)}
    reports = {name: evaluate_case(case, X, options, setup) for name, X in methods.items()}
    th = reports["result"]["thresholds"]
    print(f"{case.name}: t = {th['contact_t_mm']:.1f} mm, kept within {th['kept_within_mm']:.1f} mm, "
          f"seam margin {th['seam_margin_mm']:.0f} mm (thousandths of the input units)")
    print(format_table(["method", *(c for c, _ in COLUMNS)],
                       [[name, *summary_row(r)] for name, r in reports.items()]))
    if args.json is not None:
        write_bytes_atomic(args.json, json.dumps({"case": case.name, "methods": reports}, indent=1).encode())
    return 0


def on_template(V: np.ndarray, weld, name: str) -> np.ndarray:
    """(..., n, 3) ``V`` on the source's welded template: as it is when it has its vertex count, its welded
    vertices when it has the file's; InputError naming ``name`` otherwise."""
    if V.shape[-2] == len(weld.first):
        return V
    if V.shape[-2] == len(weld.of):
        return weld.welded(V)
    raise InputError(name, f"{V.shape[-2]} vertices: evaluate measures results on the source's template "
                           f"({len(weld.first)} vertices) or its file's layout ({len(weld.of)})")


def evaluate_animated(args) -> int:
    """``evaluate RESULT --source-animated S --target-rest T``: every frame of an animated result measured against
    its source frame (solver.sequence.metrics.sequence_quality), one line a measure."""
    from solver.io.sequences import read_sequence
    from solver.io.skinning import animated_source
    from solver.sequence.metrics import HEADLINES, sequence_quality

    result_path = args.paths[0]
    for path in (args.source_animated, args.target_rest, result_path):
        if path is None:
            raise InputError("command line", "missing --target-rest")
        if not path.exists():
            raise InputError(str(path), "no such file")
    source = animated_source(args.source_animated.read_bytes(), args.source_animated.name, args.fps,
                             mesh=args.mesh, animation=args.animation)
    weld = source.skinned.weld
    target = on_template(read_mesh(args.target_rest)[0], weld, args.target_rest.name)
    frames = on_template(read_sequence(result_path).frames, weld, result_path.name)
    if len(frames) != len(source.frames.frames):
        raise InputError(result_path.name, f"{len(frames)} frames, animation '{source.read['animation']}' has "
                                           f"{len(source.frames.frames)} (give the --fps it was sampled at)")
    up = source.frames.frames.reshape(-1, 3)[:, 1]
    options = TransferOptions(up="y", ground=float(up.min()))
    quality = sequence_quality(source.rest, target, source.faces, source.segmentation.to_json(),
                               source.frames.frames, frames, options)
    print(f"{result_path.name}: {len(frames)} frames of '{source.read['animation']}' ({source.read['character']}, "
          f"{len(source.rest)} vertices), mean and worst frame")
    for name, _, _ in HEADLINES:
        v = quality["summary"][name]
        print(f"  {name:<28} -" if v is None else
              f"  {name:<28} {v['mean']:.4g}  worst {v['worst']:.4g} (frame {v['worst_frame']})")
    t = quality["temporal"]
    print(f"  {'smoothness_ratio':<28} {t['smoothness_ratio']:.3g}")
    print(f"  {'foot_sliding_mm':<28} {t['foot_sliding_mm']['max']:.3g} max")
    if args.json is not None:
        write_bytes_atomic(args.json, json.dumps({"result": result_path.name, "source_read": source.read,
                                                  **quality}, indent=1, default=float).encode())
    return 0
