"""Re-solve after an edit of the contacts: warm from the earlier result against a cold solve, same run.

    python -m bench.resolve [--cases NAME ...] [--root examples] [--repeats N] [--out bench/out]

For every bundled case with a held part-to-part contact: a cold solve (default
options), then re-solves started from its result (``transfer(start=...)``, what
``from_job`` and ``run --from-result`` do) with (a) the same options and (b)
the largest held pose group dropped. Seconds are medians over the repeats,
setup included, in one process with one BLAS thread (as a worker runs);
the ratio is re-solve / cold from the same run. Also: the dropped group's kept
fraction before and after, how far its vertices moved (it is released, so the
part should go back towards the naive turn), the off-chain turn and the
penetrations after the edit. Writes <out>/resolve.md.
"""
import argparse
import statistics
import time
from pathlib import Path

from worker.threads import use_one_thread

use_one_thread()  # as the worker runs a job; before numpy loads

import numpy as np  # noqa: E402

from solver.io.cases import case_inputs, case_options, list_cases, load_case  # noqa: E402
from solver.evaluation.metrics import evaluate_case, metric_setup  # noqa: E402
from solver.solve.transfer import transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HEADER = ["case", "cold s", "re-solve s", "ratio", "iterations cold / re-solve", "dropped", "kept before → after",
          "its vertices moved mm", "off-chain ° after", "inside after", "drop s", "drop ratio"]


def timed(repeats: int, run):
    """(median seconds, last result) of ``repeats`` calls of run()."""
    seconds, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds), result


def largest_pose_group(groups: list[dict]) -> dict | None:
    held = [g for g in groups if g["held"] and g["kind"] == "pose"]
    return max(held, key=lambda g: (g["vertices"], g["id"])) if held else None


def bench_case(path: Path, repeats: int) -> list[str] | None:
    case = load_case(path)
    inputs, options = case_inputs(case), case_options(case)
    cold_s, cold = timed(repeats, lambda: transfer(inputs, options))
    group = largest_pose_group(cold.contact_groups)
    if group is None:
        return None
    warm_s, warm = timed(repeats, lambda: transfer(inputs, options, start=cold.vertices))
    edited = case_options(case, contacts={"drop": [group["id"]]})
    drop_s, dropped = timed(repeats, lambda: transfer(inputs, edited, start=cold.vertices))
    setup = metric_setup(inputs, options)
    members = next(g for g in setup.groups if g.id == group["id"])
    vertices = setup.recorded.pairs[members.pairs, 0]
    moved = np.linalg.norm(dropped.vertices[vertices] - cold.vertices[vertices], axis=1) * 1000
    after = next(g for g in dropped.contact_groups if g["id"] == group["id"])
    report = evaluate_case(case, dropped.vertices, edited)
    return [case.name, f"{cold_s:.2f}", f"{warm_s:.2f}", f"{warm_s / cold_s:.2f}",
            f"{cold.iterations} / {warm.iterations}", group["id"],
            f"{group['kept_fraction']:.0%} → {after['kept_fraction']:.0%}", f"{np.median(moved):.0f} (max {moved.max():.0f})",
            f"{report['naturalness']['off_chain_max_deg']:.1f}", str(report["penetration"]["non_adjacent"]["vertices"]),
            f"{drop_s:.2f}", f"{drop_s / cold_s:.2f}"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.resolve", description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", help="case names under the root (default: all)")
    parser.add_argument("--root", type=Path, default=EXAMPLES, help="folder of case folders (default: examples/)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    args = parser.parse_args(argv)
    paths = list_cases(args.root) if not args.cases else [args.root / name for name in args.cases]
    rows = [row for row in (bench_case(p, args.repeats) for p in paths) if row is not None]
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    text = "\n".join(lines)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "resolve.md").write_text(f"`python -m bench.resolve --repeats {args.repeats}`, "
                                         f"{time.strftime('%Y-%m-%d %H:%M')}\n\n{text}\n")


if __name__ == "__main__":
    main()
