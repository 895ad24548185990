"""How the solve time and memory grow with the vertex count: a case at 13.7k vertices, refined to ~2×, 4× and 8×.

    python -m bench.scaling [--case NAME] [--repeats N] [--out bench/out]

The sizes double: the bundled mesh (13.7k), its longest third of the edges
split at their midpoints (27k), libigl's upsample (every edge split: 55k), and
that with its longest third split (110k). A midpoint is linear in its edge's
ends, so one sparse matrix refines all three meshes alike and keeps the shapes
and the pose exactly; a new vertex takes the smaller part label of its edge.
Every size is solved in a fresh spawned process (as bench.run does), --repeats
times, with the iteration count fixed (30) so that time per iteration
compares; CPU seconds (the process's, all threads) say what the solve cost
where other jobs share the machine and stretch the wall time; peak MiB is that process's peak resident set (VmHWM) during the
first solve, the whole process included (what a worker needs), and beyond
what was resident before the solve. Writes <out>/scaling.md.
"""
import argparse
import multiprocessing
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import igl
import numpy as np
import scipy.sparse as sp

from bench.run import _resident_kib
from solver.io.cases import case_inputs, case_options, load_case
from solver.segmentation import Segmentation
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import transfer

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ITERATIONS = 30


def refined(inp: TransferInputs, S: sp.spmatrix, F: np.ndarray) -> TransferInputs:
    """The inputs carried by the refinement S ((n', n), rows averaging old vertices) onto faces F (m', 3);
    a new vertex takes the smallest part label among the vertices it averages."""
    S = sp.csr_matrix(S)
    rows = np.repeat(np.arange(S.shape[0]), np.diff(S.indptr))
    labels = np.full(S.shape[0], np.iinfo(np.int64).max)
    np.minimum.at(labels, rows, inp.segmentation.labels[S.indices])
    seg = Segmentation(parts=inp.segmentation.parts, labels=labels, parent=inp.segmentation.parent,
                       root=inp.segmentation.root)
    return TransferInputs(S @ inp.source_rest, S @ inp.source_pose, S @ inp.target_rest, F, seg)


def upsampled(inp: TransferInputs) -> TransferInputs:
    """Every triangle split in four (libigl's upsample): vertices n + e ≈ 4n."""
    S, F = igl.upsample_matrix(inp.faces, len(inp.source_rest))
    return refined(inp, S, F)


def longest_split(inp: TransferInputs, share: float = 1 / 3) -> TransferInputs:
    """The longest ``share`` of the edges (on source_rest; ties by index) split at their midpoints, each
    triangle re-triangulated by how many of its edges were split (red-green refinement: 2, 3 or 4 new
    triangles, orientation kept): vertices n + share·e ≈ 2n for a third of e ≈ 3n edges."""
    F, V, n = inp.faces, inp.source_rest, len(inp.source_rest)
    opposite = np.stack([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]], axis=1)  # (m, 3, 2): edge opposite corner k
    edges, edge_of = np.unique(np.sort(opposite.reshape(-1, 2), axis=1), axis=0, return_inverse=True)
    length = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    chosen = np.argsort(-length, kind="stable")[:int(round(share * len(edges)))]
    midpoint = np.full(len(edges), -1)
    midpoint[np.sort(chosen)] = n + np.arange(len(chosen))
    mid = midpoint[edge_of.reshape(-1, 3)]  # (m, 3): midpoint of the edge opposite each corner, or -1
    faces = []
    for f, m in zip(F.tolist(), mid.tolist()):
        split = [k for k in range(3) if m[k] >= 0]
        if not split:
            faces.append(f)
        elif len(split) == 3:
            a, b, c = f
            ma, mb, mc = m
            faces += [[a, mc, mb], [mc, b, ma], [mb, ma, c], [ma, mb, mc]]
        elif len(split) == 1:
            k = split[0]  # corner k keeps its place, its opposite edge is halved
            v0, v1, v2 = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
            faces += [[v0, v1, m[k]], [v0, m[k], v2]]
        else:
            k = next(k for k in range(3) if m[k] < 0)  # the one edge not split is opposite corner k
            v0, v1, v2 = f[(k + 1) % 3], f[(k + 2) % 3], f[k]  # v2 = corner k; v0v1 not split
            m01, m12, m20 = m[k], m[(k + 1) % 3], m[(k + 2) % 3]  # m01 = -1: edges v1v2 and v2v0 split
            faces += [[m20, m12, v2], [v0, v1, m12], [v0, m12, m20]]
    rows = np.r_[np.arange(n), np.repeat(n + np.arange(len(chosen)), 2)]
    cols = np.r_[np.arange(n), edges[np.sort(chosen)].ravel()]
    S = sp.csr_matrix((np.r_[np.ones(n), np.full(2 * len(chosen), 0.5)], (rows, cols)), shape=(n + len(chosen), n))
    return refined(inp, S, np.asarray(faces, np.int64))


SIZES = {"1x": lambda inp: inp, "2x": longest_split, "4x": upsampled, "8x": lambda inp: longest_split(upsampled(inp))}


def timed_size(case_path: str, size: str, repeats: int) -> dict:
    """Solve the case refined to ``size`` (a SIZES key) ``repeats`` times; meant for a fresh process."""
    case = load_case(case_path)
    inp = SIZES[size](case_inputs(case))
    options = case_options(case, "default", min_iterations=ITERATIONS, max_iterations=ITERATIONS)
    Path("/proc/self/clear_refs").write_text("5")  # restart the peak-RSS count here
    before = _resident_kib("VmRSS")
    runs, cpu, peak = [], [], None
    for _ in range(repeats):
        start = time.process_time()
        runs.append(transfer(inp, options))
        cpu.append(time.process_time() - start)
        if peak is None:
            peak = _resident_kib("VmHWM")
    return {"vertices": len(inp.source_rest), "seconds": statistics.median(r.seconds for r in runs),
            "cpu_seconds": statistics.median(cpu),
            "iterations": runs[-1].iterations, "peak_mib": peak / 1024, "added_mib": (peak - before) / 1024,
            "inside": runs[-1].penetrations["vertices_inside_other_parts"]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="hands_on_hips_thin_to_big")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", nargs="*", default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--out", type=Path, default=Path("bench/out"))
    args = parser.parse_args(argv)
    rows = []
    for size in args.sizes:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            rows.append(pool.submit(timed_size, str(EXAMPLES / args.case), size, args.repeats).result())
        print(rows[-1], flush=True)
    n0, s0 = rows[0]["vertices"], rows[0]["seconds"]
    c0 = rows[0]["cpu_seconds"]
    lines = ["| vertices | seconds (median) | CPU seconds | iterations | s / iteration | time ratio | CPU ratio | n ratio "
             "| peak MiB (process) | peak MiB (solve) | inside |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['vertices']} | {r['seconds']:.2f} | {r['cpu_seconds']:.2f} | {r['iterations']} "
              f"| {r['seconds'] / r['iterations']:.3f} | {r['seconds'] / s0:.2f} | {r['cpu_seconds'] / c0:.2f} "
              f"| {r['vertices'] / n0:.2f} | {r['peak_mib']:.0f} | {r['added_mib']:.0f} | {r['inside']} |" for r in rows]
    lines.append(f"\ncase {args.case}, {args.repeats} repeats, {ITERATIONS} iterations each")
    print("\n".join(lines))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scaling.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
