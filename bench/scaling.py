"""How the solve time grows with the vertex count: a case at 13.7k vertices and subdivided once (~55k).

    python -m bench.scaling [--case NAME] [--repeats N] [--out bench/out]

Subdivision (libigl's upsample matrix: every edge gets its midpoint) keeps the
shapes and the pose exactly; a new vertex takes the smaller part label of its
edge. Prints seconds per transfer and per iteration at both sizes and their
ratio beside the ratios n and n·log n would give; writes <out>/scaling.md.
"""
import argparse
import statistics
from pathlib import Path

import igl
import numpy as np

from solver.io.cases import case_inputs, case_options, load_case
from solver.segmentation import Segmentation
from solver.fit.transfer import TransferInputs, transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def subdivided(inp: TransferInputs) -> TransferInputs:
    """The same inputs with every triangle split in four (vertices (n + e, 3), labels carried over)."""
    S, F = igl.upsample_matrix(inp.faces, len(inp.source_rest))
    S = S.tocsr()
    labels = inp.segmentation.labels
    rows = np.repeat(np.arange(S.shape[0]), np.diff(S.indptr))
    new_labels = np.full(S.shape[0], np.iinfo(np.int64).max)
    np.minimum.at(new_labels, rows, labels[S.indices])
    seg = Segmentation(parts=inp.segmentation.parts, labels=new_labels, parent=inp.segmentation.parent,
                       root=inp.segmentation.root)
    return TransferInputs(S @ inp.source_rest, S @ inp.source_pose, S @ inp.target_rest, F, seg)


def timed(inp: TransferInputs, options, repeats: int) -> tuple[float, int]:
    runs = [transfer(inp, options) for _ in range(repeats)]
    return statistics.median(r.seconds for r in runs), runs[-1].iterations


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="hands_on_hips_thin_to_big")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    args = parser.parse_args(argv)
    case = load_case(EXAMPLES / args.case)
    options = case_options(case, "default", min_iterations=30, max_iterations=30)
    rows = []
    for inp in (case_inputs(case), subdivided(case_inputs(case))):
        seconds, iterations = timed(inp, options, args.repeats)
        rows.append((len(inp.source_rest), seconds, iterations))
    (n0, s0, i0), (n1, s1, i1) = rows
    r = n1 / n0
    lines = ["| vertices | seconds (median) | iterations | s / iteration |", "|---|---|---|---|"]
    lines += [f"| {n} | {s:.2f} | {i} | {s / i:.3f} |" for n, s, i in rows]
    lines.append(f"\ntime ratio {s1 / s0:.2f} for {r:.2f}× the vertices "
                 f"(n log n would give {r * np.log(n1) / np.log(n0):.2f}), case {args.case}")
    print("\n".join(lines))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scaling.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
