"""Outages against a deployment of its own: a Redis this module starts on a free port (never the session's, never
6379), restarted under a running job, with and without persistence; a killed work horse; a dead worker.

What each shows (docs/service.md, "Failure modes"): the worker survives a Redis restart and its job finishes (or,
when Redis forgot it, fails) once, every status answered while polling in an order that never goes back; /events
ends with an ``error`` event, not a broken body (and the command line's --wait follows on to the end); /readyz
says the truth within 5 s; a killed work horse is
``retrying`` (attempt 1 of 2) and then ``failed`` with the signal in job.json.
"""
import json
import math
import os
import shutil
import signal
import threading
import time
from datetime import datetime, timezone

import httpx
import pytest

from cli.remote import follow
from jobstore.queue import LOST
from jobstore.storage import Storage
from service import embedded_redis
from service_helpers import WorkerPool, children, free_port, serve, submit, wait_for, wait_status

RANK = {"queued": 0, "running": 1, "retrying": 1, "finished": 2, "failed": 2, "cancelled": 2}
READY_WITHIN_S = 5.0
DOWN_S = 3.0  # longer than the worker's own command retries
# a job that outlasts the outage begun at its second iteration: one that finished during it would rightly be
# answered from job.json, and show no outage at all (a fixed 40 iterations did, on a faster machine); its
# iterations take three outages at the pace a calibration job of this worker measured, so a machine of any
# speed, or one a load leaves midway, is still iterating when Redis is back
OUTLAST_S = 3 * DOWN_S
CALIBRATION_ITERATIONS = 10


class OwnRedis:
    """A redis-server on a free loopback port that this module starts, stops and restarts."""

    def __init__(self, run_dir):
        self.run_dir = run_dir
        self.url = f"redis://127.0.0.1:{free_port()}/0"
        self.data = run_dir / f"redis-{self.url.rsplit(':', 1)[1].split('/')[0]}"

    def start(self, persist: bool) -> None:
        assert embedded_redis.ensure(self.url, self.run_dir, persist=persist)

    def stop(self) -> None:
        embedded_redis.stop(self.url, self.run_dir)
        assert not embedded_redis.answers(self.url)

    def restart(self, persist: bool, down_s: float, while_down=None) -> None:
        """Stop it, call ``while_down()``, stay down ``down_s`` in all, start it again (without persistence:
        empty)."""
        self.stop()
        t0 = time.monotonic()
        if not persist:
            shutil.rmtree(self.data, ignore_errors=True)
        if while_down is not None:
            while_down()
        time.sleep(max(0.0, down_s - (time.monotonic() - t0)))
        self.start(persist)


class StatusLog(threading.Thread):
    """Polls GET /v1/jobs/{id} every 50 ms until it is terminal, keeping every status answered (503s skipped)."""

    def __init__(self, url: str, job_id: str):
        super().__init__(daemon=True)
        self.url, self.job_id, self.seen, self.unavailable = url, job_id, [], 0
        self.start()

    def run(self):
        with httpx.Client(base_url=self.url, timeout=10) as client:
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline:
                r = client.get(f"/v1/jobs/{self.job_id}")
                if r.status_code == 503:
                    self.unavailable += 1
                else:
                    assert r.status_code == 200, r.text
                    self.seen.append(r.json()["status"])
                    if RANK[self.seen[-1]] == 2 and self.seen.count(self.seen[-1]) >= 5:
                        return  # terminal, and asked again a few times
                time.sleep(0.05)

    def statuses(self) -> list[str]:
        self.join(100)
        return self.seen


def assert_never_reversed(seen: list[str]) -> str:
    """Statuses in order queued < running/retrying < terminal, one terminal value; that value."""
    runs = [s for i, s in enumerate(seen) if i == 0 or seen[i - 1] != s]
    ranks = [RANK[s] for s in seen]
    assert ranks == sorted(ranks), f"a status went back: {runs}"
    final = {s for s in seen if RANK[s] == 2}
    assert len(final) == 1, f"not exactly one terminal status: {runs}"
    return final.pop()


class EventsLog(threading.Thread):
    """Reads a job's /events stream to its end: (event, data) pairs, and the error that broke it, if any."""

    def __init__(self, url: str, job_id: str):
        super().__init__(daemon=True)
        self.url, self.job_id, self.events, self.broken, self.times = url, job_id, [], None, []
        self.start()

    def run(self):
        event = None
        try:
            with httpx.stream("GET", f"{self.url}/v1/jobs/{self.job_id}/events", timeout=30) as r:
                for line in r.iter_lines():
                    if line.startswith("event: "):
                        event = line[7:]
                    elif line.startswith("data: "):
                        self.events.append((event, json.loads(line[6:])))
                        self.times.append(time.monotonic())  # for a failure's timeline
        except httpx.HTTPError as exc:  # a body cut short: what a server traceback mid-stream gives
            self.broken = exc


@pytest.fixture(scope="module")
def chaos(tmp_path_factory, service_values):
    """A deployment on a Redis of its own (append-only file: it persists), its API in a thread; one worker
    pool. The API process's RQ callbacks read get_settings(): this module's environment while it runs."""
    from jobstore.settings import Settings, get_settings
    redis = OwnRedis(tmp_path_factory.mktemp("chaos-redis"))
    redis.start(persist=True)
    values = {**service_values, "redis_url": redis.url, "queue_name": f"chaos-{os.getpid()}",
              "storage_dir": str(tmp_path_factory.mktemp("chaos-storage")), "worker_heartbeat_interval_s": 2,
              "worker_redis_retry_s": 1}  # outages past 1 s go through the worker's supervisor loop
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPE_TRANSFER_")}
    env.update({f"SHAPE_TRANSFER_{k.upper()}": str(v) for k, v in values.items()})
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    get_settings.cache_clear()
    settings = Settings(**values)
    pool = WorkerPool(env, tmp_path_factory.mktemp("chaos-worker-logs"))
    try:
        with serve(settings) as url:
            yield {"redis": redis, "settings": settings, "url": url, "pool": pool,
                   "client": httpx.Client(base_url=url, timeout=30)}
    finally:
        pool.stop_all()
        redis.stop()
        os.environ.clear()
        os.environ.update(saved)
        get_settings.cache_clear()


def ready(client) -> bool:
    return client.get("/readyz").status_code == 200


def one_worker(chaos) -> str:
    """The name of the pool's one live worker, started if there is none, once /readyz counts it."""
    pool, client = chaos["pool"], chaos["client"]
    names = pool.alive()
    name = names[0] if names else pool.start("chaos")
    wait_for(lambda: ready(client), 30, what=f"{name} to be ready")
    return name


@pytest.fixture(scope="module")
def outlasting_iterations(chaos, case_files) -> int:
    """Iterations that take OUTLAST_S on this deployment's worker, from a calibration job's own report: its
    solve's seconds past the set-up over its iterations (the last step among them: the pace it gives is, if
    anything, slower than the iterations')."""
    client = chaos["client"]
    one_worker(chaos)
    job = submit(client, case_files, max_iterations=CALIBRATION_ITERATIONS, min_iterations=CALIBRATION_ITERATIONS)
    assert wait_status(client, job["id"], {"finished", "failed"}, timeout=120)["status"] == "finished"
    report = Storage(chaos["settings"].storage_dir).read_json(job["id"], "report.json")
    pace = (report["seconds"] - report["timings"]["setup"]) / report["iterations"]
    return 2 + math.ceil(OUTLAST_S / pace)


def running(client, job_id: str, iteration: int = 2, attempt: int = 1) -> dict:
    """The job's status once attempt ``attempt`` runs (job.json says so: the work horse writes it as it starts)
    and the progress has reached ``iteration`` (a retry's progress can be the earlier attempt's for a while)."""
    def check():
        body = client.get(f"/v1/jobs/{job_id}").json()
        p = body["progress"]
        started = body["status"] == "running" and body["attempts"] >= attempt
        return body if started and p and p["iteration"] >= iteration else None
    return wait_for(check, 60, 0.05, what=f"attempt {attempt} of job {job_id} to reach iteration {iteration}")


def seconds_until(predicate, timeout: float) -> float:
    """Seconds until ``predicate()`` holds (AssertionError past ``timeout``)."""
    t0 = time.monotonic()
    wait_for(predicate, timeout, 0.05)
    return time.monotonic() - t0


def test_redis_restart_under_a_running_job(chaos, case_files, outlasting_iterations):
    """A persistent Redis down for 3 s while a job runs (longer than the worker's command retries): the worker
    works on, the job finishes once, after the outage (its record's finished_at says so), /events ends with an
    error event, /readyz says not ready during the outage and ready again within 5 s."""
    client, redis, pool = chaos["client"], chaos["redis"], chaos["pool"]
    name = one_worker(chaos)
    job = submit(client, case_files, max_iterations=outlasting_iterations, min_iterations=outlasting_iterations)
    log = StatusLog(chaos["url"], job["id"])
    running(client, job["id"])
    events = EventsLog(chaos["url"], job["id"])
    followed = {}  # what `shape-transfer submit --wait` ends with: it follows again after the error event
    cli_thread = threading.Thread(target=lambda: followed.update(
        follow(httpx.Client(base_url=chaos["url"], timeout=30), job, quiet=True)), daemon=True)
    cli_thread.start()
    # the stream has read the job once before Redis goes: one that connects late, after the worker finished the
    # job during the outage, would rightly answer `done` from job.json (CI saw that once)
    wait_for(lambda: events.events, 10, 0.02, what="the events stream's first event")
    time.sleep(0.2)  # the command line's stream too

    def not_ready():
        r = client.get("/readyz")
        assert r.status_code == 503 and r.json()["redis"] is False, r.text
    down = time.monotonic()
    redis.restart(persist=True, down_s=DOWN_S, while_down=not_ready)
    up, back_at = time.monotonic(), datetime.now(timezone.utc)
    assert seconds_until(lambda: ready(client), READY_WITHIN_S + 1) <= READY_WITHIN_S

    assert assert_never_reversed(log.statuses()) == "finished", log.seen
    assert log.unavailable > 0, "the outage was never seen"
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["attempts"] == 1 and done["iterations"] == outlasting_iterations and done["worker"] == name
    record = Storage(chaos["settings"].storage_dir).read_record(job["id"])
    assert record.status == "finished"
    assert record.finished_at > back_at, f"the job finished {back_at - record.finished_at} before Redis was back"
    assert client.get(done["links"]["result_glb"]).status_code == 200
    assert pool.alive() == [name], "the worker must survive the restart"
    events.join(30)
    assert events.broken is None and events.events, events.broken
    last, data = events.events[-1]
    timeline = [(event, round(t - down, 2)) for (event, _), t in zip(events.events, events.times)]
    assert last == "error" and data["code"] == "not_ready", (timeline, round(up - down, 2), data)
    cli_thread.join(30)
    assert followed.get("status") == "finished", followed


def test_redis_restart_without_persistence(chaos, case_files, outlasting_iterations):
    """A Redis that comes back empty: the running job it forgot fails once, with the reason; the worker lives
    on, registers again and /readyz says ready within 5 s, busy or idle; the next job runs."""
    client, redis, pool = chaos["client"], chaos["redis"], chaos["pool"]
    name = one_worker(chaos)
    job = submit(client, case_files, max_iterations=outlasting_iterations, min_iterations=outlasting_iterations)
    log = StatusLog(chaos["url"], job["id"])
    running(client, job["id"])
    redis.restart(persist=False, down_s=0.5)
    assert seconds_until(lambda: ready(client), READY_WITHIN_S + 1) <= READY_WITHIN_S  # busy
    assert assert_never_reversed(log.statuses()) == "failed", log.seen
    record = Storage(chaos["settings"].storage_dir).read_record(job["id"])
    assert record.status == "failed" and record.error == LOST
    assert client.get(f"/v1/jobs/{job['id']}").json()["error"] == LOST

    wait_for(lambda: client.get("/readyz").json()["workers"] == 1, 10)
    redis.restart(persist=False, down_s=0.5)
    assert seconds_until(lambda: ready(client), READY_WITHIN_S + 1) <= READY_WITHIN_S  # idle
    assert pool.alive() == [name]
    after = submit(client, case_files, max_iterations=2)
    assert wait_status(client, after["id"], {"finished", "failed"}, timeout=30)["status"] == "finished"
    redis.restart(persist=True, down_s=0)  # persistent again for what follows


def test_dead_worker_is_not_ready_within_5s(chaos):
    client, pool = chaos["client"], chaos["pool"]
    name = one_worker(chaos)
    pool.kill(name)
    assert seconds_until(lambda: not ready(client), READY_WITHIN_S + 1) <= READY_WITHIN_S
    assert client.get("/readyz").json()["reason"] == "no worker is alive on the queue"


def test_killed_work_horse_is_retried_then_failed_in_job_json(chaos, case_files, outlasting_iterations):
    """SIGKILL of the work horse (what the OOM killer does), not of the worker: job.json says ``retrying``
    (attempt 1 of 2 lost) and then ``failed`` with the signal; the worker survives both."""
    client, pool = chaos["client"], chaos["pool"]
    storage = Storage(chaos["settings"].storage_dir)
    first = one_worker(chaos)
    job = submit(client, case_files, max_iterations=outlasting_iterations, min_iterations=outlasting_iterations)
    log = StatusLog(chaos["url"], job["id"])
    running(client, job["id"])
    # a warm stop first, so that this worker does not take the retry at once and `retrying` stays visible
    pool.procs[first].send_signal(signal.SIGTERM)
    horse, = children(pool.procs[first].pid)
    os.kill(horse, signal.SIGKILL)
    pool.procs[first].wait(20)
    retrying = client.get(f"/v1/jobs/{job['id']}").json()
    assert retrying["status"] == "retrying" and (retrying["attempts"], retrying["max_attempts"]) == (1, 2)
    assert "attempt 1 of 2 stopped: its work horse was killed by SIGKILL" in retrying["error"], retrying
    assert storage.read_record(job["id"]).status == "retrying"

    second = one_worker(chaos)
    running(client, job["id"], attempt=2)
    os.kill(children(pool.procs[second].pid)[0], signal.SIGKILL)
    assert assert_never_reversed(log.statuses()) == "failed", log.seen
    record = storage.read_record(job["id"])
    assert record.status == "failed" and record.attempts == 2, record
    assert record.error.startswith("attempt 2 of 2 stopped: its work horse was killed by SIGKILL"), record.error
    assert record.error.endswith("no retries left")
    assert client.get(f"/v1/jobs/{job['id']}").json()["error"] == record.error
    assert pool.alive() == [second]
