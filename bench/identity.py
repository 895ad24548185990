"""Identity transfers: the source's own rest shape as target should give back the source pose.

    python -m bench.identity [--cases NAME ...] [--out bench/out]

Prints, per case and variant (preset × offsets), the mean and max distance in
mm between the result and source_pose, and writes <out>/identity.md.
"""
import argparse
from pathlib import Path

import numpy as np

from solver.io.cases import case_inputs, case_options, load_case
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
VARIANTS = {
    "default": dict(preset="default"),
    "default, delta volumes": dict(preset="default", volume_targets="delta"),
    "default, target offsets": dict(preset="default", shape_offsets="target"),
    "paper": dict(preset="paper"),
    "paper, delta offsets+volumes": dict(preset="paper", shape_offsets="delta", volume_targets="delta"),
}


def identity_row(case_name: str, variant: dict) -> dict:
    case = load_case(EXAMPLES / case_name)
    inp = case_inputs(case)
    same = TransferInputs(inp.source_rest, inp.source_pose, inp.source_rest, inp.faces, inp.segmentation)
    overrides = {k: v for k, v in variant.items() if k != "preset"}
    result = transfer(same, case_options(case, variant["preset"], **overrides))
    d = np.linalg.norm(result.vertices - inp.source_pose, axis=1) * 1000.0
    return {"mean_mm": float(d.mean()), "max_mm": float(d.max()), "iterations": result.iterations,
            "seconds": result.seconds}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=["hands_on_hips_thin_to_big", "step_contact_free"])
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    args = parser.parse_args(argv)
    lines = ["| case | variant | mean mm | max mm | iterations | s |", "|---|---|---|---|---|---|"]
    for name in args.cases:
        for label, variant in VARIANTS.items():
            r = identity_row(name, variant)
            lines.append(f"| {name} | {label} | {r['mean_mm']:.3f} | {r['max_mm']:.2f} | {r['iterations']} "
                         f"| {r['seconds']:.1f} |")
            print(lines[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "identity.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
