"""The throughput benchmark: a queue of jobs on 1 worker, then on 2, through the real service.

    python -m bench.throughput [--jobs 20] [--example hand_on_belly] [--max-iterations 8] [--repeats 3]
                               [--sequence-frames 60 [--quality-every 10]] [--out bench/out]

One Redis (the embedded redis-server, a free port), one API process (uvicorn) on a local storage folder and
worker processes (``python -m worker``, one BLAS thread each), all on this machine. Per repeat and per worker
count (1 and 2, alternating which goes first): RQ is suspended, the jobs are submitted with no worker running (the
queue fills; the submit latency is the API's own, with no solve running), the workers are started and registered
(they wait, suspended), RQ is resumed, and the makespan runs from the resume to the last job's finished_at.
``--sequence-frames N``: the queue is ``--jobs`` sequence jobs instead (default 1), the bundled walk resampled to
N frames (bench.sequences), each split into chunks that the workers share (jobstore.sequences).

Reported: the median makespan of each count, the ratio (1 worker / 2 workers; 2.0 is perfect), each job's time in
its worker (from its record's started_at to finished_at), the CPU seconds per job of every process (the work
horses, the worker processes around them, Redis, the API: /proc, so the figures hold on a loaded machine where the
wall clock does not), and what the shared parts cost per job: the API's submit latency, the Redis commands (INFO
commandstats, the whole run's) and the stored files (count and bytes, which with storage=s3 are the PUTs to the
object store). For a sequence, the CPU seconds of each of its parts (report.json ``stages``) and the ratio they
predict on 2 workers, each part scheduled on the first free worker in queue order: what the wall clock gives on a
quiet machine. Those figures give the model in docs/service.md of how far throughput grows with machines before
Redis, the object store or the API saturate. Writes <out>/throughput.md and <out>/throughput.json
(throughput-sequence.* for a sequence).
"""
import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

import httpx
from redis import Redis
from rq.suspension import resume, suspend

from bench.deployment import ROOT, LocalDeployment


class QueueDeployment(LocalDeployment):
    """bench.deployment's loopback deployment, plus stopping workers (a queue is timed on 1, then on 2)."""

    def __enter__(self) -> "QueueDeployment":
        super().__enter__()
        self.redis = Redis.from_url(self.redis_url)
        self.storage = self.tmp / "storage"
        self.client = httpx.Client(base_url=self.url, timeout=120)
        self.live: list[subprocess.Popen] = []
        deadline = time.monotonic() + 60
        while True:  # the API answers (ready() needs a worker, and none runs while the queue fills)
            try:
                self.client.get("/healthz").raise_for_status()
                return self
            except httpx.HTTPError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def scale(self, n: int) -> None:
        """Exactly ``n`` live workers: new ones started (and registered), extra ones stopped (SIGTERM: after
        their job)."""
        while len(self.live) > n:
            proc = self.live.pop()
            os.killpg(proc.pid, 15)
            proc.wait(60)
        if len(self.live) < n:
            while len(self.live) < n:
                self.start_worker()
                self.live.append(self.procs[-1])
            self.ready(n)


def redis_commands(redis: Redis) -> int:
    return sum(v["calls"] for k, v in redis.info("commandstats").items() if k.startswith("cmdstat_"))


def process_cpu(pid: int) -> tuple[float, float]:
    """(CPU seconds of process ``pid`` itself, of its children it has waited for: RQ's work horses), /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks, (int(fields[13]) + int(fields[14])) / ticks


def cpu_snapshot(dep: "QueueDeployment") -> dict:
    """CPU seconds so far of the work horses (all workers'), the worker processes, Redis and the API."""
    workers = [process_cpu(p.pid) for p in dep.live]
    return {"horses": sum(c for _, c in workers), "workers": sum(w for w, _ in workers),
            "redis": process_cpu(int(dep.redis.info("server")["process_id"]))[0],
            "api": process_cpu(dep.procs[0].pid)[0]}


def example_submission(example: str, options: dict) -> dict:
    """The form of a single-pose job of bundled case ``example``."""
    return {"data": {"example": example, "options": json.dumps(options)}}


def sequence_submission(frames: int, options: dict, quality_every: int) -> dict:
    """The form of a sequence job: the bundled walk resampled to ``frames`` frames (bench.sequences), uploaded."""
    from bench.sequences import SEQUENCES, resampled
    from solver.io.meshes import mesh_bytes
    from solver.io.sequences import load_sequence_case, npz_bytes
    case = load_sequence_case(SEQUENCES / "walk_thin_to_big")
    walk, fps = resampled(case.frames, case.fps, frames)
    return {"files": {"source_rest": ("rest.ply", mesh_bytes(case.source_rest, case.faces, "ply")),
                      "target_rest": ("target.ply", mesh_bytes(case.target_rest, case.faces, "ply")),
                      "segmentation": ("seg.json", json.dumps(case.segmentation).encode()),
                      "source_frames": (f"walk{frames}.npz", npz_bytes(walk, case.faces, fps))},
            "data": {"options": json.dumps(options), "sequence": json.dumps({"quality_every": quality_every})}}


def sequence_stages(report: dict) -> dict:
    """CPU seconds of each part of a finished sequence job (its report.json ``stages``), in queue order."""
    st = report["stages"]
    return {"chunks": [p["cpu_seconds"] for p in st["chunks"]], "smoothing": st["smoothing"]["cpu_seconds"],
            "finish": [p["cpu_seconds"] for p in st["finish"]], "assembly": st["assembly"]["cpu_seconds"]}


def stage_makespan(stages: dict, workers: int) -> float:
    """Seconds a sequence takes on ``workers`` free workers if every part takes its CPU seconds: the chunks, then
    the smoothing, then the finish jobs, then the assembly, each part on the first free worker in queue order."""
    def spread(parts: list[float]) -> float:
        free = [0.0] * workers
        for p in parts:
            free[free.index(min(free))] += p
        return max(free)
    return spread(stages["chunks"]) + stages["smoothing"] + spread(stages["finish"]) + stages["assembly"]


def run_queue(dep: QueueDeployment, n_workers: int, n_jobs: int, submission: dict) -> dict:
    """One queue of ``n_jobs`` (each the form ``submission``) on ``n_workers``, timed from the resume of
    registered, waiting workers."""
    dep.scale(0)
    suspend(dep.redis)  # an idle worker blocked in its dequeue would take a job at once, suspended or not
    submit_s, ids = [], []
    for _ in range(n_jobs):
        tic = time.perf_counter()
        r = dep.client.post("/v1/jobs", **submission)
        submit_s.append(time.perf_counter() - tic)
        r.raise_for_status()
        ids.append(r.json()["id"])
    dep.scale(n_workers)  # they start, see the suspension before their first dequeue, and wait
    commands = redis_commands(dep.redis)
    cpu = cpu_snapshot(dep)
    resume(dep.redis)
    resumed = datetime.now(timezone.utc)

    def records() -> list[dict]:
        return [json.loads((dep.storage / "jobs" / job / "job.json").read_text()) for job in ids]
    while True:  # read from the folder, not the API, so that waiting adds no Redis commands
        current = records()
        if all(r["status"] in ("finished", "failed", "cancelled") for r in current):
            break
        time.sleep(0.2)
    time.sleep(0.5)  # the last horse reaped by its worker, so that its CPU time is its parent's children's
    used = {k: (v - cpu[k]) / n_jobs for k, v in cpu_snapshot(dep).items()}
    commands = redis_commands(dep.redis) - commands - 2  # the workers' for the whole queue, the two INFOs off
    bad = [r for r in current if r["status"] != "finished"]
    if bad:
        raise RuntimeError(f"job {bad[0]['id']}: {bad[0]['status']} {bad[0].get('error')}")
    started = [datetime.fromisoformat(r["started_at"]) for r in current]
    finished = [datetime.fromisoformat(r["finished_at"]) for r in current]
    makespan = (max(finished) - resumed).total_seconds()
    in_worker = [(f - b).total_seconds() for b, f in zip(started, finished)]
    files = stored = 0
    for job in ids:
        sizes = [p.stat().st_size for p in (dep.storage / "jobs" / job).rglob("*") if p.is_file()]
        files, stored = files + len(sizes), stored + sum(sizes)
    out = {"workers": n_workers, "makespan_s": makespan, "jobs_per_s": n_jobs / makespan,
           "job_in_worker_s_median": statistics.median(in_worker),
           "submit_s_median": statistics.median(submit_s), "submit_s_max": max(submit_s),
           "redis_commands_per_job": commands / n_jobs, "files_per_job": files / n_jobs,
           "stored_bytes_per_job": stored / n_jobs, **{f"cpu_{k}_s_per_job": v for k, v in used.items()}}
    reports = [json.loads((dep.storage / "jobs" / job / "report.json").read_text()) for job in ids]
    if "stages" in reports[0]:
        stages = [sequence_stages(r) for r in reports]
        out["stages"] = stages[0]
        out["predicted_ratio"] = statistics.median(stage_makespan(st, 1) / stage_makespan(st, 2) for st in stages)
        out["serial_cpu_fraction"] = statistics.median((st["smoothing"] + st["assembly"]) / stage_makespan(st, 1)
                                                       for st in stages)
    return out


def summarise(runs: list[dict]) -> dict:
    by = {n: [r for r in runs if r["workers"] == n] for n in (1, 2)}
    med = {n: {k: statistics.median(r[k] for r in rs) for k in rs[0] if k not in ("workers", "stages")}
           for n, rs in by.items()}
    return {"median": med, "ratio": med[1]["makespan_s"] / med[2]["makespan_s"],
            "ratios": [a["makespan_s"] / b["makespan_s"] for a, b in zip(by[1], by[2])]}


def model(summary: dict, n_jobs: int) -> dict:
    """How many single-pose workers each shared part carries before it saturates, from this run's per-job
    figures: a worker finishes a job every t_job seconds (1-worker makespan / jobs, queue overheads included).
    One API process spends submit_s of its core per job; Redis does ~100,000 simple commands/s on one core
    (redis-benchmark's usual order; the commands here are small HSET/GET/ZADD); a single SeaweedFS or MinIO
    node takes ~1,000 small PUTs/s on a plain disk and its 1 GbE link carries ~110 MB/s (orders of magnitude,
    stated, not measured here)."""
    one = summary["median"][1]
    t_job = one["makespan_s"] / n_jobs
    return {"t_job_s": t_job,
            "workers_per_api_process": t_job / one["submit_s_median"],
            "workers_per_redis": t_job * 100_000 / one["redis_commands_per_job"],
            "workers_per_object_store_node": t_job * 1_000 / one["files_per_job"],
            "workers_per_object_store_link": t_job * 110e6 / one["stored_bytes_per_job"],
            "object_store_mb_per_s_per_worker": one["stored_bytes_per_job"] / t_job / 1e6}


def markdown(out: dict) -> str:
    s, m = out["summary"], out["model"]
    what = (f"{out['jobs']} sequence job(s) of {out['sequence_frames']} frames (the walk resampled, quality of every "
            f"{out['quality_every']}th frame)" if out["sequence_frames"] else
            f"{out['jobs']} single-pose jobs (`{out['example']}`)")
    lines = [f"# Throughput: {what}, options {json.dumps(out['options'])}, 1 vs 2 workers",
             "", f"{out['machine']}; {out['repeats']} repeats, medians; load average at start "
             f"{out['load_before']}, at end {out['load_after']} (the machine is shared with other sessions).", "",
             "| workers | makespan (s) | jobs/s | job in its worker (s) | submit (s) | Redis commands/job | "
             "files/job | KB/job | CPU s/job: horses | workers | Redis | API |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in (1, 2):
        r = s["median"][n]
        lines.append(f"| {n} | {r['makespan_s']:.1f} | {r['jobs_per_s']:.2f} | {r['job_in_worker_s_median']:.2f} | "
                     f"{r['submit_s_median']:.3f} | {r['redis_commands_per_job']:.0f} | {r['files_per_job']:.0f} | "
                     f"{r['stored_bytes_per_job'] / 1e3:.0f} | {r['cpu_horses_s_per_job']:.2f} | "
                     f"{r['cpu_workers_s_per_job']:.3f} | {r['cpu_redis_s_per_job']:.3f} | "
                     f"{r['cpu_api_s_per_job']:.3f} |")
    lines += ["", f"Ratio 1 worker / 2 workers: **{s['ratio']:.2f}x** (per repeat: "
              f"{', '.join(f'{x:.2f}' for x in s['ratios'])}).", ""]
    if "predicted_ratio" in s["median"][1]:
        st = out["runs"][0]["stages"]
        lines += [f"The sequence's parts, CPU seconds (first run): chunks "
                  f"{', '.join(f'{x:.2f}' for x in st['chunks'])}; "
                  f"smoothing {st['smoothing']:.2f}; finish {', '.join(f'{x:.2f}' for x in st['finish'])}; assembly "
                  f"{st['assembly']:.2f}. On one worker only the smoothing and the assembly run: "
                  f"{s['median'][1]['serial_cpu_fraction']:.0%} of the CPU time; scheduled on 2 workers in queue "
                  f"order, the parts' CPU times predict **{s['median'][1]['predicted_ratio']:.2f}x** (1-worker runs; "
                  f"{s['median'][2]['predicted_ratio']:.2f}x from the 2-worker runs' CPU times).", ""]
    lines += [f"Model (bench/throughput.py `model`): a worker finishes a job every {m['t_job_s']:.2f} s; one API "
              f"process saturates at ~{m['workers_per_api_process']:.0f} busy workers (submit validation), Redis at "
              f"~{m['workers_per_redis']:.0f}, one object-store node at ~{m['workers_per_object_store_node']:.0f} by "
              f"PUTs and ~{m['workers_per_object_store_link']:.0f} by its 1 GbE link "
              f"({m['object_store_mb_per_s_per_worker']:.2f} MB/s written per worker).", ""]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.throughput", description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, help="jobs in the queue (default: 20 single-pose, 1 sequence)")
    parser.add_argument("--example", default="hand_on_belly")
    parser.add_argument("--max-iterations", type=int,
                        help="options.max_iterations (default: 8 for single-pose jobs, the service's for a sequence)")
    parser.add_argument("--sequence-frames", type=int, default=0, help="queue sequence jobs of this many frames")
    parser.add_argument("--quality-every", type=int, default=10, help="a sequence's quality_every")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    args = parser.parse_args(argv)
    frames = args.sequence_frames
    jobs = args.jobs or (1 if frames else 20)
    iterations = args.max_iterations or (None if frames else 8)
    options = {"max_iterations": iterations} if iterations else {}
    submission = (sequence_submission(frames, options, args.quality_every) if frames
                  else example_submission(args.example, options))
    load_before = os.getloadavg()
    runs = []
    # a sequence's frames are uploaded: room for a long one
    with QueueDeployment("throughput", args.out / "logs", {"max_upload_bytes": 1 << 28,
                                                           "max_request_bytes": 1 << 29}) as dep:
        for repeat in range(args.repeats):
            for n in ((1, 2) if repeat % 2 == 0 else (2, 1)):  # alternate, so a drift in load hits both
                runs.append(run_queue(dep, n, jobs, submission))
                print(json.dumps(runs[-1]), flush=True)
    summary = summarise(runs)
    out = {"jobs": jobs, "example": None if frames else args.example, "sequence_frames": frames,
           "quality_every": args.quality_every if frames else None, "options": options, "repeats": args.repeats,
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "load_before": " ".join(f"{x:.1f}" for x in load_before),
           "load_after": " ".join(f"{x:.1f}" for x in os.getloadavg()),
           "runs": runs, "summary": summary, "model": model(summary, jobs)}
    args.out.mkdir(parents=True, exist_ok=True)
    name = "throughput-sequence" if frames else "throughput"
    (args.out / f"{name}.json").write_text(json.dumps(out, indent=1))
    (args.out / f"{name}.md").write_text(markdown(out))
    print(markdown(out))


if __name__ == "__main__":
    main()
