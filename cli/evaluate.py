"""``evaluate``: quality measures of a result on a bundled case, beside every baseline."""
import argparse
import json
from pathlib import Path

import numpy as np

from solver.io.cases import case_inputs, case_options, load_case
from solver.evaluation.deformation_transfer import deformation_transfer
from solver.io.meshes import read_mesh, write_bytes_atomic
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.io.validate import check_same_template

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
    ev.add_argument("case_dir", type=Path, help="a bundled example folder")
    ev.add_argument("result", type=Path, help="the result mesh (.ply, .obj, .glb), same vertex order")
    ev.add_argument("--json", type=Path, help="write every measure of every method here")
    ev.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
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
