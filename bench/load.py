"""Load benchmark: latency of GET /v1/jobs/{id} (status reads) with many concurrent pollers while a job runs.

Loopback only and bounded: it starts its own Redis, API (uvicorn, as `make up` runs it) and one worker
(bench/deployment.py), submits one long job (the bundled example with many iterations) and waits until it is
running, then ``--pollers`` asyncio tasks (default 200, each on its own keep-alive connection) each read the
job's status,
wait ``--interval`` seconds (default 1 s, the studio page's polling interval) and read again, for
``--seconds`` (default 20, after a ``--warmup`` of 3 s that is not counted). It reports the p50, p90, p99 and
max of the status reads, the achieved request rate and any error, then cancels the job and stops everything.
``--streams`` (default 0) more clients hold the job's progress stream (GET /v1/jobs/{id}/events, SSE) open
meanwhile, as the studio page does, and count the events they get.
The pollers run in this process, on the same machine, so their own CPU time is part of what they measure.

Latency depends on what else the machine runs (the load average is reported with it); the API's CPU time per
status read does much less, so it is measured too: over the polling, and over ``--sequential`` (1000) reads
one after another.

    python -m bench.load [--pollers 200] [--streams 0] [--interval 1] [--seconds 20] [--out bench/out]

Writes bench/out/load.json and load.md; exits 1 when p99 is over ``--target-ms`` (default 500) or any read
failed.
"""
import argparse
import asyncio
import json
import os
import platform
import random
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from bench.deployment import ROOT, LocalDeployment

EXAMPLE = "step_contact_free"
LONG_JOB = {"max_iterations": 5000, "min_iterations": 5000}


class Connection:
    """One keep-alive HTTP/1.1 connection to the API, reading answers by Content-Length (uvicorn always
    sends one here). A load generator of its own: httpx costs several ms of CPU per request, more than the
    API it measures, on the same two cores."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.reader = self.writer = None

    async def get(self, path: str) -> tuple[int, bytes]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        self.writer.write(f"GET {path} HTTP/1.1\r\nHost: {self.host}\r\n\r\n".encode())
        head = await self.reader.readuntil(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        length = next(int(line.split(":", 1)[1]) for line in lines if line.lower().startswith("content-length:"))
        return int(lines[0].split()[1]), await self.reader.readexactly(length)

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def poll(url: str, path: str, interval: float, warm: float, stop: float, latencies: list[float],
               errors: list[str]) -> None:
    """One poller on its own connection: GET ``path`` every ``interval`` s (after each answer) until
    ``stop``; the latency of every read that started after ``warm`` goes to ``latencies``, and anything but
    a running 200 to ``errors``."""
    address = httpx.URL(url)
    connection = Connection(address.host, address.port)
    await asyncio.sleep(random.uniform(0, interval))  # spread the pollers over one interval, as clients are
    try:
        while (now := time.perf_counter()) < stop:
            try:
                code, body = await connection.get(path)
                failure = None if code == 200 and json.loads(body)["status"] == "running" else f"{code} {body[:120]}"
            except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
                failure = f"{type(exc).__name__}: {exc}"
                await connection.close()
                connection = Connection(address.host, address.port)
            elapsed = time.perf_counter() - now
            if now >= warm:
                latencies.append(elapsed)
                if failure:
                    errors.append(failure)
            await asyncio.sleep(max(0.0, interval - elapsed) if interval else 0.0)
    finally:
        await connection.close()


async def follow(url: str, path: str, stop: float, events: list[int], errors: list[str]) -> None:
    """One progress stream held open on its own connection until ``stop``; the events it got go to ``events``,
    a stream that ends or fails before ``stop`` to ``errors``."""
    address = httpx.URL(url)
    reader, writer = await asyncio.open_connection(address.host, address.port)
    writer.write(f"GET {path} HTTP/1.1\r\nHost: {address.host}\r\nAccept: text/event-stream\r\n\r\n".encode())
    got = 0
    try:
        while (left := stop - time.perf_counter()) > 0:
            try:
                chunk = await asyncio.wait_for(reader.read(65536), timeout=left)
            except asyncio.TimeoutError:
                break
            if not chunk:
                errors.append("stream ended before the run did")
                break
            got += chunk.count(b"event:")
    except OSError as exc:
        errors.append(f"stream {type(exc).__name__}: {exc}")
    finally:
        events.append(got)
        writer.close()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sequential_cpu_ms(client: httpx.Client, path: str, pid: int, n: int) -> float:
    """The API process's CPU milliseconds per GET ``path``, over ``n`` reads one after another."""
    before = cpu_seconds(pid)
    for _ in range(n):
        client.get(path).raise_for_status()
    return round((cpu_seconds(pid) - before) / n * 1000, 2)


async def measure(url: str, job_id: str, pollers: int, streams: int, interval: float, seconds: float,
                  warmup: float, api_pid: int) -> dict:
    latencies, errors, events = [], [], []
    start = time.perf_counter()
    warm, stop = start + warmup, start + warmup + seconds
    tasks = [asyncio.create_task(poll(url, f"/v1/jobs/{job_id}", interval, warm, stop, latencies, errors))
             for _ in range(pollers)]
    tasks += [asyncio.create_task(follow(url, f"/v1/jobs/{job_id}/events", stop, events, errors))
              for _ in range(streams)]
    await asyncio.sleep(max(0.0, warm - time.perf_counter()))
    cpu_before, mine_before, counted_before = cpu_seconds(api_pid), cpu_seconds(os.getpid()), len(latencies)
    await asyncio.gather(*tasks)
    cpu_used, counted = cpu_seconds(api_pid) - cpu_before, max(len(latencies) - counted_before, 1)
    mine_used = cpu_seconds(os.getpid()) - mine_before
    ms = np.asarray(latencies) * 1000
    return {"pollers": pollers, "streams": streams, "stream_events_min": min(events) if events else None,
            "interval_s": interval, "seconds": seconds, "reads": len(ms),
            "api_cpu_ms_per_read": round(cpu_used / counted * 1000, 2),
            "poller_cpu_ms_per_read": round(mine_used / counted * 1000, 2),
            "rate_per_s": round(len(ms) / seconds, 1), "errors": len(errors), "error_examples": errors[:5],
            **{f"p{q}_ms": round(float(np.percentile(ms, q)), 1) for q in (50, 90, 99)},
            "max_ms": round(float(ms.max()), 1)}


def run(args) -> dict:
    with LocalDeployment("load", args.out) as d:
        d.start_worker()
        d.ready(1)
        with httpx.Client(base_url=d.url, timeout=60) as client:
            r = client.post("/v1/jobs", data={"example": EXAMPLE, "options": json.dumps(LONG_JOB)})
            r.raise_for_status()
            job_id = r.json()["id"]
            deadline = time.monotonic() + 60
            while client.get(f"/v1/jobs/{job_id}").json()["status"] != "running":
                if time.monotonic() > deadline:
                    raise RuntimeError(f"job {job_id} did not start")
                time.sleep(0.2)
            api_pid = d.procs[0].pid
            load_before = os.getloadavg()[0]
            result = asyncio.run(measure(d.url, job_id, args.pollers, args.streams, args.interval, args.seconds,
                                         args.warmup, api_pid))
            result["load_average"] = [round(load_before, 1), round(os.getloadavg()[0], 1)]
            result["sequential_api_cpu_ms"] = {
                "status": sequential_cpu_ms(client, f"/v1/jobs/{job_id}", api_pid, args.sequential),
                "healthz": sequential_cpu_ms(client, "/healthz", api_pid, args.sequential)}
            status = client.get(f"/v1/jobs/{job_id}").json()
            result["job_iteration_at_end"] = (status.get("progress") or {}).get("iteration")
            client.delete(f"/v1/jobs/{job_id}")
    return result


def markdown(result: dict, meta: dict, target_ms: float) -> str:
    verdict = "meets" if result["p99_ms"] <= target_ms and not result["errors"] else "misses"
    seq = result["sequential_api_cpu_ms"]
    return "\n".join([
        "# Load: status reads while a job runs", "",
        f"{meta['machine']}, {meta['date']}; `python -m bench.load --pollers {result['pollers']} "
        f"--streams {result['streams']} "
        f"--interval {result['interval_s']:g} --seconds {result['seconds']:g}`; load average "
        f"{result['load_average'][0]} before, {result['load_average'][1]} after.", "",
        "| pollers | interval s | reads | reads/s | p50 ms | p90 ms | p99 ms | max ms | errors | API CPU ms/read |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {result['pollers']} | {result['interval_s']:g} | {result['reads']} | {result['rate_per_s']} | "
        f"{result['p50_ms']} | {result['p90_ms']} | {result['p99_ms']} | {result['max_ms']} | {result['errors']} | "
        f"{result['api_cpu_ms_per_read']} |",
        "", f"Sequential reads: the API spends {seq['status']} ms of CPU per status read, {seq['healthz']} ms per "
            "/healthz (the framework's own cost).",
        "", (f"{result['streams']} progress streams held open meanwhile; each got at least "
             f"{result['stream_events_min']} events (the API CPU per read above includes serving them)."
             if result["streams"] else "No progress stream open."),
        "", f"p99 {verdict} the {target_ms:g} ms target. One job running on one worker throughout "
            f"(iteration {result['job_iteration_at_end']} at the end).", ""])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pollers", type=int, default=200)
    parser.add_argument("--streams", type=int, default=0, help="progress streams (SSE) held open meanwhile")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between a poller's reads (0: none)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--warmup", type=float, default=3.0)
    parser.add_argument("--target-ms", type=float, default=500.0)
    parser.add_argument("--sequential", type=int, default=1000, help="reads for the sequential CPU figure")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    random.seed(0)
    result = run(args)
    meta = {"machine": f"{platform.node()} ({os.cpu_count()} CPUs, {platform.processor() or platform.machine()})",
            "date": time.strftime("%Y-%m-%d %H:%M")}
    (args.out / "load.json").write_text(json.dumps({"meta": meta, "result": result}, indent=1))
    (args.out / "load.md").write_text(markdown(result, meta, args.target_ms))
    print((args.out / "load.md").read_text())
    return 0 if result["p99_ms"] <= args.target_ms and not result["errors"] else 1


if __name__ == "__main__":
    sys.exit(main())
