"""The sequence benchmark: the bundled pose sequences through solver.sequence.solve, and one through the service.

    python -m bench.sequences [--names walk_thin_to_big ...] [--cold-every 6] [--no-service]
                              [--service-frames 60] [--out bench/out]

Per sequence (examples/sequences/*), in one process, one run:
- per-frame time and iterations of the warm-started frames, and of cold
  starts of every --cold-every-th frame solved again from its source frame
  with the same options (the same machine, the same run), with the energy
  each reached;
- smoothness: mean second difference of the vertex trajectories, result
  against source (target ≤ 1.2), before and after the filter;
- contact frames: the frames whose source holds contact pairs and the share of them the delivered frames keep,
  by pairs and on the surface (solver.sequence.metrics.contact_frames), beside the smoothness ratio;
- foot sliding: largest horizontal motion from one frame to the next of the
  pinned ground contacts where the source's own are planted (target < 5 mm),
  raw (the pins alone) and final (filter + lock), and how far the lock moved
  any vertex;
- per-frame penetrations, contacts kept and shape error (solver.evaluation.metrics on
  every frame), mean and worst frame;
- seams: the chunked solve (the default, what the service does) against one
  warm chain (chunk_frames=0) of the same sequence.
Then the service: a 60-frame walk (the bundled walk resampled in time) as a
job with one worker, then with two, through a real Redis, API and worker
processes: wall time of each and the largest difference between the two results.
Writes <out>/sequences.md and <out>/sequences.json.
"""
import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from worker.threads import use_one_thread

use_one_thread()  # as the worker runs the frames; before numpy loads

import numpy as np  # noqa: E402

from solver.evaluation.metrics import MM
from solver.options import preset_options
from solver.segmentation import load_segmentation
from solver.sequence.solve import (LOCK_RADIUS_RATIO, SequenceOptions, finish_frames, frame_templates, retarget_sequence,
                             second_difference, sequence_template, smooth_frames)
from solver.io.sequences import list_sequence_cases, load_sequence_case, npz_bytes
from solver.sequence.metrics import contact_frames, frame_quality, summarise, temporal_quality
from solver.solve.transfer import prepare_template, solve_pose

ROOT = Path(__file__).resolve().parents[1]
SEQUENCES = ROOT / "examples" / "sequences"


def run_sequence(path: Path, cold_every: int, chunked_vs_chain: bool) -> dict:
    case = load_sequence_case(path)
    seg = load_segmentation(case.segmentation, len(case.source_rest), case.faces)
    options = preset_options("default", up=case.info.get("up", "y"))
    template = prepare_template(case.source_rest, case.target_rest, case.faces, seg, options)
    seq = SequenceOptions()
    result = retarget_sequence(template, case.frames, seq, fps=case.fps)
    rep = result.report()
    owned = {}
    for r in result.reports:  # the chunk that owns a frame reports last for it
        owned[r.frame] = r
    warm = [r for r in result.reports if r.warm]
    cold_chunk_starts = [r for r in result.reports if not r.warm]

    # cold starts of sampled frames: what a chunk's first frame gets (same options, same ground)
    tp, _ = frame_templates(sequence_template(template, result.ground), seq)
    cold = []
    for k in range(cold_every // 2, len(case.frames), cold_every):
        res = solve_pose(tp, case.frames[k])
        cold.append({"frame": k, "seconds": res.seconds, "iterations": res.iterations,
                     "energy": res.energy["total"][-1], "warm_energy": owned[k].final_energy,
                     "warm_seconds": owned[k].seconds, "warm_iterations": owned[k].iterations,
                     "warm": owned[k].warm})

    unlocked = finish_frames(result.raw, case.frames, result.pinned, result.fps,
                             seq.model_copy(update={"lock_pins": False}), sequence_template(template, result.ground))
    lock_moved = float(np.linalg.norm(result.frames - unlocked, axis=2).max() * MM)
    temporal = temporal_quality(case.frames, result.frames, result.pinned, options.up, result.raw)
    temporal["second_difference_filtered_unlocked_mm"] = second_difference(unlocked) * MM
    temporal["lock_moved_max_mm"] = lock_moved
    for signal, cutoff in (("positions", 6.0), ("positions", 2.0)):  # the paper's filter, for comparison
        alt = smooth_frames(result.raw, case.frames, result.pinned, result.fps,
                            seq.model_copy(update={"filter_signal": signal, "cutoff_hz": cutoff}),
                            LOCK_RADIUS_RATIO * template.scale)
        temporal[f"smoothness_ratio_{signal}_{cutoff:g}hz"] = second_difference(alt) / second_difference(case.frames)
    q_options = options.model_copy(update={"ground": result.ground})
    per_frame = frame_quality(case.source_rest, case.target_rest, case.faces, case.segmentation, case.frames,
                              result.frames, q_options)
    source_quality = summarise(frame_quality(case.source_rest, case.target_rest, case.faces, case.segmentation,
                                             case.frames, case.frames, q_options, list(range(0, len(case.frames), 6))))
    out = {"name": case.name, "frames": len(case.frames), "fps": case.fps, "vertices": len(case.source_rest),
           "seconds": result.seconds, "setup_seconds": template.seconds,
           "finish_seconds_per_frame": result.timings["finish"] / len(case.frames),
           "warm": {"frames": len(warm), "seconds_mean": float(np.mean([r.seconds for r in warm])),
                    "iterations_mean": float(np.mean([r.iterations for r in warm]))},
           "chunk_cold_starts": {"frames": len(cold_chunk_starts),
                                 "seconds_mean": float(np.mean([r.seconds for r in cold_chunk_starts])),
                                 "iterations_mean": float(np.mean([r.iterations for r in cold_chunk_starts]))},
           "cold_resolves": cold,
           "temporal": temporal, "quality": {"summary": summarise(per_frame), "per_frame": per_frame},
           "contact_frames": contact_frames(per_frame),
           "source_quality_summary": source_quality,
           "report": {k: rep[k] for k in ("seconds_per_frame", "iterations_per_frame", "timings")}}
    if chunked_vs_chain:
        chain = retarget_sequence(template, case.frames, seq.model_copy(update={"chunk_frames": 0}), fps=case.fps)
        d = np.linalg.norm(chain.frames - result.frames, axis=2) * MM
        out["chunked_vs_chain"] = {"max_mm": float(d.max()), "mean_mm": float(d.mean()),
                                   "per_frame_max_mm": [round(float(x), 2) for x in d.max(axis=1)],
                                   "chain_seconds": chain.seconds,
                                   "chain_smoothness_ratio": temporal_quality(case.frames, chain.frames,
                                                                              chain.pinned, options.up)[
                                       "smoothness_ratio"]}
    return out


# -- the service ----------------------------------------------------------------------------

def resampled(frames: np.ndarray, fps: float, n: int) -> tuple[np.ndarray, float]:
    """n frames spanning the same time as ``frames`` (linear in time): a longer, denser sequence."""
    t = np.linspace(0, len(frames) - 1, n)
    i = np.minimum(np.floor(t).astype(int), len(frames) - 2)
    w = (t - i)[:, None, None]
    return (1 - w) * frames[i] + w * frames[i + 1], fps * (n - 1) / (len(frames) - 1)


def run_service(n_frames: int, log_dir: Path) -> dict:
    import httpx

    from bench.deployment import LocalDeployment

    case = load_sequence_case(SEQUENCES / "walk_thin_to_big")
    frames, fps = resampled(case.frames, case.fps, n_frames)
    from solver.io.meshes import mesh_bytes
    files = {"source_rest": ("rest.ply", mesh_bytes(case.source_rest, case.faces, "ply")),
             "target_rest": ("target.ply", mesh_bytes(case.target_rest, case.faces, "ply")),
             "segmentation": ("seg.json", json.dumps(case.segmentation).encode()),
             "source_frames": ("walk60.npz", npz_bytes(frames, case.faces, fps))}
    out = {"frames": n_frames, "fps": fps, "runs": []}
    with LocalDeployment("seq", log_dir, {"max_upload_bytes": 1 << 28, "max_request_bytes": 1 << 29}) as d:
        client = httpx.Client(base_url=d.url, timeout=120)
        results = {}
        for n_workers in (1, 2):
            while d.workers < n_workers:
                d.start_worker()
            d.ready(n_workers)
            tic = time.perf_counter()
            r = client.post("/v1/jobs", files=files,
                            data={"sequence": json.dumps({"quality_every": 10})})
            r.raise_for_status()
            job = r.json()["id"]
            while True:
                s = client.get(f"/v1/jobs/{job}").json()
                if s["status"] in ("finished", "failed", "cancelled"):
                    break
                time.sleep(0.5)
            wall = time.perf_counter() - tic
            if s["status"] != "finished":
                raise RuntimeError(f"service job {job}: {s['status']} {s.get('error')}")
            data = client.get(f"/v1/jobs/{job}/result.npz").content
            import io
            with np.load(io.BytesIO(data)) as z:
                results[n_workers] = z["frames"].astype(np.float64)
            report = json.loads((d.tmp / "storage" / "jobs" / job / "report.json").read_text())
            out["runs"].append({"workers": n_workers, "wall_s": wall, "job": job,
                                "chunks": report["chunks"],
                                "foot_sliding_mm": report["quality"]["temporal"]["foot_sliding_mm"],
                                "smoothness_ratio": report["quality"]["temporal"]["smoothness_ratio"]})
        out["max_difference_mm"] = float(np.linalg.norm(results[1] - results[2], axis=2).max() * MM)
        out["speedup"] = out["runs"][0]["wall_s"] / out["runs"][1]["wall_s"]
    return out


# -- the report -----------------------------------------------------------------------------

def fmt(x, digits=2):
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def markdown(results: list[dict], service: dict | None, meta: dict) -> str:
    lines = ["# Sequence benchmark", "",
             f"`python -m bench.sequences` on {meta['machine']}, {meta['date']}; default solver preset "
             f"(max {meta['max_iterations']} iterations cold), default sequence options "
             f"(warm frames ≤ {meta['warm_max']} iterations, chunks of {meta['chunk_frames']} frames, "
             f"{meta['cutoff']} Hz filter of the {meta['signal']}, pinned feet locked). Times are wall seconds on this machine, "
             "one process, same run.", "",
             "## Time per frame: warm start against cold start", "",
             "| sequence | frames | warm frame s (its) | cold re-solve s (its) | warm / cold time | energy warm / cold "
             "| finish s / frame |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        cold = [c for c in r["cold_resolves"] if c["warm"]]
        cs = np.mean([c["seconds"] for c in cold]) if cold else None
        ci = np.mean([c["iterations"] for c in cold]) if cold else None
        ratio = r["warm"]["seconds_mean"] / cs if cs else None
        e = np.mean([c["warm_energy"] / c["energy"] for c in cold]) if cold else None
        lines.append(f"| {r['name']} | {r['frames']} | {fmt(r['warm']['seconds_mean'])} "
                     f"({fmt(r['warm']['iterations_mean'], 1)}) | {fmt(cs)} ({fmt(ci, 1)}) | {fmt(ratio)} | {fmt(e)} "
                     f"| {fmt(r['finish_seconds_per_frame'])} |")
    lines += ["", "Cold: the same frames (every few) solved again from their source frame, with the same options "
              "and ground (what a chunk's first frame gets); energy: the total energy a warm frame ended at over the "
              "cold solve's; finish: the filter, the foot lock and the last step (penetrations out) on the delivered "
              "frames, per frame, which every frame needs once, warm or cold.", "",
              "## Smoothness and foot sliding", "",
              "| sequence | 2nd diff source mm | raw | filtered | smoothness ratio | ratio, positions 6 / 2 Hz "
              "| contact frames | kept by pairs | on the surface | foot sliding raw max mm | final max mm "
              "| lock moved ≤ mm |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        t, c = r["temporal"], r["contact_frames"]
        lines.append(f"| {r['name']} | {fmt(t['second_difference_source_mm'], 3)} | {fmt(t['second_difference_raw_mm'], 3)} "
                     f"| {fmt(t['second_difference_result_mm'], 3)} | {fmt(t['smoothness_ratio'])} "
                     f"| {fmt(t['smoothness_ratio_positions_6hz'])} / {fmt(t['smoothness_ratio_positions_2hz'])} "
                     f"| {c['frames']} | {fmt(c['kept_by_pairs'])} | {fmt(c['kept_on_surface'])} "
                     f"| {fmt(t['foot_sliding_raw_mm']['max'])} | {fmt(t['foot_sliding_mm']['max'])} "
                     f"| {fmt(t['lock_moved_max_mm'])} |")
    lines += ["", "Smoothness ratio: mean second difference of the result's vertex trajectories over the source's "
              "(target ≤ 1.2); the paper's filter of the positions at 6 and 2 Hz for comparison. Contact frames: those whose "
              "source holds contact pairs; kept by pairs: the share of them keeping 90 % of their pairs within 2t; on "
              "the surface: the share where every held group touches the part it touches. Foot sliding: largest horizontal motion between consecutive frames of a pinned "
              "ground contact whose source vertex is planted (< 1 mm); raw = the solver's pins alone (free within "
              "pin_slack·t), final = after the filter and the lock (target < 5 mm).", "",
              "## Quality over the sequence (every frame)", "",
              "| sequence | penetrating vertices mean / worst (frame) | max depth mm worst | below ground worst "
              "| contacts kept mean / worst | edge error % mean | source: penetrating mean |",
              "|---|---|---|---|---|---|---|"]
    for r in results:
        s, src = r["quality"]["summary"], r["source_quality_summary"]

        def mw(key, digits=1, pct=False):
            v = s.get(key)
            if v is None:
                return "–"
            k = 100 if pct else 1
            return f"{v['mean'] * k:.{digits}f} / {v['worst'] * k:.{digits}f} ({v['worst_frame']})"
        lines.append(f"| {r['name']} | {mw('penetrating_vertices')} | {fmt((s.get('penetration_max_depth_mm') or {}).get('worst'))} "
                     f"| {fmt((s.get('below_ground_vertices') or {}).get('worst'))} | {mw('contacts_kept_fraction', 0, True)} "
                     f"| {fmt((s.get('edge_error_mean_pct') or {}).get('mean'))} "
                     f"| {fmt((src.get('penetrating_vertices') or {}).get('mean'), 1)} |")
    lines += ["", "Contacts kept: % of each frame's source contact pairs within 2t (– where the source has none). "
              "Source: the untouched source frames measured against the target (every 6th frame).", ""]
    chained = [r for r in results if "chunked_vs_chain" in r]
    if chained:
        lines += ["## Chunks against one warm chain", "",
                  "| sequence | max mm | mean mm | chain s | chunked s | chain smoothness ratio |", "|---|---|---|---|---|---|"]
        for r in chained:
            c = r["chunked_vs_chain"]
            lines.append(f"| {r['name']} | {fmt(c['max_mm'])} | {fmt(c['mean_mm'])} | {fmt(c['chain_seconds'], 1)} "
                         f"| {fmt(r['seconds'], 1)} | {fmt(c['chain_smoothness_ratio'])} |")
        lines += ["", "The solver is not converged to the millimetre in its iteration budget, so a chunk's cold "
                  "start and the previous chunk's warm chain differ; the overlap blend spreads the difference. "
                  "Chunk layout is a function of the frame count only, so every run (local or service, 1 or N "
                  "workers) gives the same chunks.", ""]
    if service:
        lines += ["## Service: one worker against two", "",
                  f"A {service['frames']}-frame walk at {service['fps']:.1f} fps (the bundled walk resampled), "
                  "submitted as a sequence job to a real API, Redis and worker processes; wall time from submit "
                  "to finished (assembly and the quality of every 10th frame included).", "",
                  "| workers | wall s | chunks (worker, s) | foot sliding max mm | smoothness ratio |",
                  "|---|---|---|---|---|"]
        for run in service["runs"]:
            chunks = ", ".join(f"{c['index']}: {c['worker']} {c['seconds']:.0f}" for c in run["chunks"])
            lines.append(f"| {run['workers']} | {run['wall_s']:.1f} | {chunks} | {fmt(run['foot_sliding_mm']['max'])} "
                         f"| {fmt(run['smoothness_ratio'])} |")
        lines += ["", f"Speed-up {service['speedup']:.2f}×; the two results differ by at most "
                  f"{service['max_difference_mm']:.4f} mm (same chunks, whichever worker ran them).", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--names", nargs="*", help="sequence names (default: all under examples/sequences)")
    parser.add_argument("--cold-every", type=int, default=6)
    parser.add_argument("--chain", nargs="*", default=["walk_thin_to_big"],
                        help="sequences also solved as one warm chain (chunked vs chain)")
    parser.add_argument("--no-service", action="store_true")
    parser.add_argument("--service-frames", type=int, default=60)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for path in list_sequence_cases(SEQUENCES):
        if args.names and path.name not in args.names:
            continue
        tic = time.perf_counter()
        results.append(run_sequence(path, args.cold_every, path.name in (args.chain or [])))
        print(f"{path.name}: {time.perf_counter() - tic:.0f} s", flush=True)
    service = None if args.no_service else run_service(args.service_frames, args.out)
    o, seq = preset_options("default"), SequenceOptions()
    meta = {"machine": f"{platform.node()} ({os.cpu_count()} CPUs, {platform.processor() or platform.machine()})",
            "date": time.strftime("%Y-%m-%d"), "max_iterations": o.max_iterations,
            "warm_max": seq.warm_max_iterations, "chunk_frames": seq.chunk_frames, "cutoff": seq.cutoff_hz,
            "signal": seq.filter_signal}
    (args.out / "sequences.json").write_text(json.dumps({"meta": meta, "sequences": results, "service": service},
                                                        indent=1, default=float))
    (args.out / "sequences.md").write_text(markdown(results, service, meta))
    print((args.out / "sequences.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
