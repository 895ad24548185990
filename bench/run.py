"""The benchmark: every example case through the solver's presets and every baseline.

    python -m bench.run [--cases NAME ...] [--root examples] [--presets default paper] [--repeats N]
                        [--max-iters N] [--no-studio] [--out bench/out]

--root bench/heldout runs the held-out cases (bodies and poses the solver was
not tuned on; bench/heldout/README.md) instead of the bundled examples.

Over all the bundled examples it then runs the studio-like characters' animation
(bench.studio: examples/studio/, both ways through the command line's whole run
beside a plain bone retarget of the same motion, and anny's A-posed walk onto
the T-posed character) into <out>/studio.json and a section of results.md;
--no-studio skips it.

Every method is measured with solver.evaluation.metrics on the same case setup, so the
numbers compare. Writes <out>/results.md (the table), <out>/results.json
(every measure) and <out>/<case>.png (source pose, naive, deformation
transfer and the solver's result per preset; penetrating vertices red, kept
contacts green, lost contacts orange).

What is timed and how: each method that computes something (the solver per
preset, deformation transfer) runs in a fresh spawned process, --repeats times
in a row; seconds is the median wall time of one call (setup included, case
loading excluded). Peak memory is that process's peak resident set size
during the first call minus its resident size just before it (Linux VmHWM,
reset through /proc/self/clear_refs): everything the call allocated,
numpy, libigl and scipy alike, but not memory already resident.
"""
import argparse
import json
import multiprocessing
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from bench.render import BASE_COLOR, render_views
from bench.studio import studio_markdown, studio_runs
from cli.evaluate import COLUMNS, format_table, summary_row
from solver.io.cases import Case, case_inputs, case_options, list_cases, load_case
from solver.solve.deformation_transfer import deformation_transfer
from solver.evaluation.metrics import counted_penetrations, evaluate_case, kept_contacts, metric_setup
from solver.options import PRESETS
from solver.solve.transfer import transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RED, GREEN, ORANGE = np.array([0.85, 0.1, 0.1]), np.array([0.1, 0.7, 0.2]), np.array([0.95, 0.55, 0.1])


def _resident_kib(field: str) -> int:
    """A memory line of /proc/self/status (VmRSS, VmHWM) in KiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def timed_method(case_path: str, method: str, preset: str | None, repeats: int, max_iters: int | None) -> dict:
    """Run ``method`` ('solver' with ``preset``, or 'deformation_transfer') on a case, ``repeats`` times.

    Meant for a fresh process: vertices of the last run, median seconds, iterations, peak memory (MiB).
    """
    case = load_case(case_path)
    inputs = case_inputs(case)
    options = case_options(case, preset, max_iterations=max_iters) if method == "solver" else None
    Path("/proc/self/clear_refs").write_text("5")  # restart the peak-RSS count here
    before = _resident_kib("VmRSS")
    seconds, peak, out = [], None, {}
    for _ in range(repeats):
        start = time.perf_counter()
        if method == "solver":
            result = transfer(inputs, options)
            vertices = result.vertices
            out.update(iterations=result.iterations, converged=result.converged, timings=result.timings)
        else:
            vertices = deformation_transfer(inputs)
        seconds.append(time.perf_counter() - start)
        if peak is None:
            peak = (_resident_kib("VmHWM") - before) / 1024
    return {**out, "vertices": vertices, "seconds": statistics.median(seconds), "seconds_all": seconds,
            "peak_mib": peak}


def run_isolated(*args) -> dict:
    """timed_method in a fresh spawned process, so memory and caches start from the same place."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(timed_method, *args).result()


def vertex_colors(V: np.ndarray, case_setup) -> np.ndarray:
    """(n, 3) colours: kept contact pairs green, lost ones orange, counted penetrations red."""
    colors = np.tile(BASE_COLOR, (len(V), 1))
    pairs, _ = kept_contacts(V, case_setup)
    colors[case_setup.contacts.pairs[~pairs].ravel()] = ORANGE
    colors[case_setup.contacts.pairs[pairs].ravel()] = GREEN
    pens, _ = counted_penetrations(V, case_setup)
    colors[pens.vertex] = RED
    return colors


def bench_case(case: Case, presets: list[str], repeats: int, max_iters: int | None, out: Path) -> dict:
    """Every method on one case: {method: {metrics..., seconds, iterations, peak_mib}}; renders <case>.png."""
    options = case_options(case)
    setup = metric_setup(case_inputs(case), options)
    runs = {"source_pose": {"vertices": case.meshes["source_pose"]}}
    if "target_pose_naive" in case.meshes:
        runs["naive"] = {"vertices": case.meshes["target_pose_naive"]}
    runs["deformation_transfer"] = run_isolated(str(case.path), "deformation_transfer", None, repeats, None)
    for preset in presets:
        print(f"  {case.name}: solver '{preset}'...", file=sys.stderr, flush=True)
        try:
            runs[f"ours_{preset}"] = run_isolated(str(case.path), "solver", preset, repeats, max_iters)
        except Exception as exc:  # a failed preset is a result of the benchmark, not its end
            runs[f"ours_{preset}"] = {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"}
    panels = [{"vertices": r["vertices"], "faces": case.faces, "title": name,
               "vertex_colors": vertex_colors(r["vertices"], setup)} for name, r in runs.items() if "vertices" in r]
    render_views(panels, out / f"{case.name}.png", title=case.name)
    report = {}
    for name, r in runs.items():
        metrics = evaluate_case(case, r["vertices"], options, setup) if "vertices" in r else {}
        report[name] = {**metrics, **{k: v for k, v in r.items() if k != "vertices"}}
    return report


def _cost_cells(r: dict) -> list[str]:
    if "seconds" not in r:
        return ["-", "-", "-"]
    iters = f"{r['iterations']}{'' if r['converged'] else '*'}" if "iterations" in r else "-"
    return [f"{r['seconds']:.2f}", iters, f"{r['peak_mib']:.0f}"]


HEADER = ["case", "method", *(c for c, _ in COLUMNS), "seconds", "iterations", "peak MiB"]


def table_rows(results: dict) -> list[list[str]]:
    rows = []
    for case, methods in results.items():
        for name, r in methods.items():
            cells = summary_row(r) if "penetration" in r else ["failed (below)"] + ["-"] * (len(COLUMNS) - 1)
            rows.append([case, name, *cells, *_cost_cells(r)])
    return rows


def failures(results: dict) -> list[str]:
    return [f"{case} {name}: {r['error']}" for case, m in results.items() for name, r in m.items() if "error" in r]


def speedups(results: dict) -> list[list[str]]:
    """Per case: paper seconds / default seconds, from the same run."""
    rows = []
    for case, m in results.items():
        d, p = m.get("ours_default", {}), m.get("ours_paper", {})
        if "seconds" in d and "seconds" in p:
            rows.append([case, f"{d['seconds']:.2f}", f"{p['seconds']:.2f}", f"{p['seconds'] / d['seconds']:.1f}×",
                         f"{d['iterations']} / {p['iterations']}"])
    return rows


def machine() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "cpus": multiprocessing.cpu_count(),
            "numpy": np.__version__}


def markdown(results: dict, args, info: dict) -> str:
    legend = "\n".join(f"- **{title}**: {meaning}" for title, meaning in COLUMNS)
    parts = [
        "# Benchmark results", "",
        f"`python -m bench.run --presets {' '.join(args.presets)} --repeats {args.repeats}"
        + ("" if args.root == EXAMPLES else f" --root {args.root}")
        + (f" --max-iters {args.max_iters}" if args.max_iters else "") + "`, "
        + f"{time.strftime('%Y-%m-%d %H:%M')}, {info['cpus']} CPUs, {info['platform']}, Python {info['python']}.", "",
        "Lengths in mm (thousandths of the input units, metres). Contacts kept within 2t. "
        "seconds: median wall time of one call (setup included) over the repeats; iterations marked * hit "
        "the cap without converging; peak MiB: peak resident memory of the call in a fresh process beyond "
        "what was resident before it.", "",
        legend, "",
        format_table(HEADER, table_rows(results), markdown=True), "",
        *(f"- failed: {line}" for line in failures(results)),
    ]
    rows = speedups(results)
    if rows:
        parts += ["## Speed-up of the default preset over the paper preset", "",
                  format_table(["case", "default s", "paper s", "speed-up", "iterations default / paper"],
                               rows, markdown=True), ""]
    return "\n".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.run", description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", help="case names under the root (default: all)")
    parser.add_argument("--root", type=Path, default=EXAMPLES, help="folder of case folders (default: examples/)")
    parser.add_argument("--presets", nargs="*", default=["default", "paper"], choices=sorted(PRESETS))
    parser.add_argument("--repeats", type=int, default=3, help="solver runs per method; seconds is their median")
    parser.add_argument("--max-iters", type=int, help="override every preset's iteration cap")
    parser.add_argument("--no-studio", action="store_true",
                        help="skip the studio-like characters' animations (run over all the bundled examples)")
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    args = parser.parse_args(argv)
    paths = list_cases(args.root) if not args.cases else [args.root / name for name in args.cases]
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for path in paths:
        case = load_case(path)
        print(f"{case.name}...", file=sys.stderr, flush=True)
        results[case.name] = bench_case(case, args.presets, args.repeats, args.max_iters, args.out)
    info = machine()
    summary = {"machine": info, "arguments": vars(args), "cases": results}
    (args.out / "results.json").write_text(json.dumps(summary, indent=1, default=str))
    text = markdown(results, args, info)
    if args.root == EXAMPLES and not args.cases and not args.no_studio:
        print("studio characters...", file=sys.stderr, flush=True)
        runs = studio_runs(args.out)
        (args.out / "studio.json").write_text(json.dumps(runs, indent=1, default=float))
        text += "\n## Studio-like characters (bench.studio)\n\n" + studio_markdown(runs) + "\n"
    (args.out / "results.md").write_text(text)
    print(format_table(HEADER, table_rows(results)))
    for line in failures(results):
        print("failed:", line)
    rows = speedups(results)
    if rows:
        print(format_table(["case", "default s", "paper s", "speed-up", "iterations"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
