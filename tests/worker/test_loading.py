"""A job's loading (fetching, reading and validating its inputs) can be cancelled and has a time limit of its own.

A deployment of its own: a queue, an API on it, and one real worker whose loading lasts at least 30 s (the
loading_min_s test hook: the job's real inputs read again and again) under a 4 s load_timeout_s. Times are the
job record's own (started_at, finished_at), against the moment the cancel was asked for.
"""
import os
import time
from datetime import datetime

import httpx
import pytest
from rq import Worker

from service_helpers import WorkerPool, serve, upload, wait_for

LOAD_TIMEOUT_S = 4
LOADING_MIN_S = 30


@pytest.fixture(scope="module")
def slow_loading(settings, service_env, tmp_path_factory):
    """(API URL, worker pool) of the deployment: a worker with loading_min_s and load_timeout_s set."""
    from jobstore.queue import JobQueue
    ours = settings.model_copy(update={"queue_name": f"test-loading-{os.getpid()}"})
    env = {**service_env, "SHAPE_TRANSFER_QUEUE_NAME": ours.queue_name,
           "SHAPE_TRANSFER_LOADING_MIN_S": str(LOADING_MIN_S), "SHAPE_TRANSFER_LOAD_TIMEOUT_S": str(LOAD_TIMEOUT_S)}
    pool = WorkerPool(env, tmp_path_factory.mktemp("loading-worker-logs"))
    name = pool.start("w-loading")
    redis = JobQueue(ours).redis
    try:
        wait_for(lambda: Worker.find_by_key(Worker.redis_worker_namespace_prefix + name, connection=redis), 60,
                 what=f"{name} to register")
        with serve(ours) as url:
            yield url, pool
    finally:
        pool.stop_all()


def submitted(url: str, case_files) -> dict:
    """An uploaded one-pose job, once its worker runs its loading (its status: running, phase loading)."""
    r = httpx.post(url + "/v1/jobs", files=upload(case_files), timeout=60)
    assert r.status_code == 202, r.text

    def loading():
        body = httpx.get(url + r.headers["location"], timeout=10).json()
        return body if body["status"] == "running" and (body["progress"] or {}).get("phase") == "loading" else None
    return wait_for(loading, 30, interval=0.05, what="the job to be loading")


def when(stamp: str) -> float:
    """A record's timestamp (UTC, ISO 8601) as seconds since the epoch."""
    return datetime.fromisoformat(stamp).timestamp()


def ended(url: str, job: dict) -> dict:
    """The job's status once it is finished, failed or cancelled."""
    def final():
        body = httpx.get(url + job["links"]["self"], timeout=10).json()
        return body if body["status"] in ("finished", "failed", "cancelled") else None
    return wait_for(final, 60, what="the job to end")


def test_a_job_is_cancelled_while_it_loads(slow_loading, case_files, settings):
    url, _ = slow_loading
    job = submitted(url, case_files)
    asked = time.time()
    r = httpx.delete(url + job["links"]["self"], timeout=10)
    assert r.status_code == 202 and r.json()["cancel_requested"], r.text
    done = ended(url, job)
    assert done["status"] == "cancelled", done
    stopped_s, loaded_s = when(done["finished_at"]) - asked, when(done["finished_at"]) - when(done["started_at"])
    print(f"\ncancelled {stopped_s:.2f} s after the request, {loaded_s:.2f} s into its loading")
    assert stopped_s < 2.0, f"cancelled {stopped_s:.2f} s after the request"
    assert loaded_s < LOAD_TIMEOUT_S  # the cancel ended the loading, neither its limit nor its end
    assert done["attempts"] == 1 and done["error"] is None


def test_a_job_loading_past_load_timeout_s_fails_with_that_reason(slow_loading, case_files):
    url, _ = slow_loading
    job = submitted(url, case_files)
    done = ended(url, job)
    assert done["status"] == "failed", done
    assert done["error"] == f"loading took longer than {LOAD_TIMEOUT_S} s (load_timeout_s)"
    loaded_s = when(done["finished_at"]) - when(done["started_at"])
    print(f"\nfailed {loaded_s:.2f} s into its loading")
    assert LOAD_TIMEOUT_S <= loaded_s < LOAD_TIMEOUT_S + 2.0, loaded_s
    assert done["attempts"] == 1  # its own limit: not retried


def test_job_timeout_s_still_ends_a_job_while_it_loads(settings, monkeypatch):
    """RQ's job timeout (SIGALRM, in the job's thread) ends the wait for a loading running on its own thread:
    a real SimpleWorker in this process runs a bundled example's job, its loading 3 s, its job_timeout_s 1."""
    from rq import Queue, SimpleWorker

    from jobstore.queue import JobQueue
    from jobstore.records import JobRecord
    from jobstore.settings import get_settings
    from jobstore.storage import Storage, new_job_id, utcnow
    monkeypatch.setenv("SHAPE_TRANSFER_JOB_TIMEOUT_S", "1")
    monkeypatch.setenv("SHAPE_TRANSFER_LOADING_MIN_S", "3")
    get_settings.cache_clear()
    storage, job_id = Storage(settings.storage_dir), new_job_id()
    storage.write_record(JobRecord(id=job_id, created_at=utcnow(), example="step_contact_free",
                                   options={"max_iterations": 1}), storage.staging_dir(job_id))
    storage.commit(job_id)
    queue = Queue(f"{settings.queue_name}-load-timeouts", connection=JobQueue(settings).redis)
    job = queue.enqueue("worker.jobs.run_transfer", job_id, job_id=job_id, job_timeout=1)
    try:
        tic = time.monotonic()
        SimpleWorker([queue], connection=queue.connection).execute_job(job, queue)
        took = time.monotonic() - tic
    finally:
        monkeypatch.undo()
        get_settings.cache_clear()
    record = storage.read_record(job_id)
    assert record.status == "failed" and record.error == "timed out after 1 s (job_timeout_s)", record.error
    assert took < 2.5, took
