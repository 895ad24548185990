"""An outage of the object store (storage=s3) under a running job: SeaweedFS SIGKILLed mid-solve, then started again
on the same ports and data. While it is down the API answers 503 JSON ``not_ready`` (status, list, POST; /readyz
not ready; an /events stream already open ends with an ``error`` event), never a 500 or a reset; the worker skips
the partial energy.json and waits out its result writes, so the job finishes, at attempt 1, once the store is back.
Beside it, against a port nothing listens on: how long the API's, a worker's and a best-effort operation take to
give up, and which answers of a store count as an outage.

The outage lasts ``S3_OUTAGE_S`` seconds (10 in the suite; ``S3_OUTAGE_S=75`` gives the issue's 75 s), and longer
where need be: it ends only once the job has finished solving, so its result writes meet the outage whatever the
machine's speed. The job record's own timestamps show it: started before the outage, finished after the restart.
"""
import json
import os
import threading
import time

import httpx
import pytest
from botocore.exceptions import ClientError
from redis import Redis
from rq.job import Job

from jobstore.records import JobRecord
from jobstore.s3 import is_outage
from jobstore.storage import StorageUnavailable, utcnow
from service_helpers import SeaweedFS, WorkerPool, free_port, serve, submit, upload, wait_for

OUTAGE_S = float(os.environ.get("S3_OUTAGE_S", "10"))
# iterations enough for the outage to begin mid-solve (it begins at the second): the solve's progress writes meet it
ITERATIONS = 40
JOB = "20260101T000000-0123456789"
RANK = {"queued": 0, "running": 1, "retrying": 1, "finished": 2, "failed": 2, "cancelled": 2}


@pytest.fixture(scope="module")
def outage(tmp_path_factory, service_values):
    """An API (in a thread) and one worker process, each on a storage_dir of its own, both storage=s3 on one
    SeaweedFS that the test kills and starts again."""
    from jobstore.settings import Settings
    store = SeaweedFS(tmp_path_factory.mktemp("seaweedfs-outage"))
    values = {**service_values, "storage": "s3", "s3_endpoint_url": store.endpoint, "s3_bucket": "outage-test",
              "s3_prefix": f"o{os.getpid()}/", "s3_access_key_id": store.access_key,
              "s3_secret_access_key": store.secret_key, "queue_name": f"test-outage-{os.getpid()}",
              "storage_dir": str(tmp_path_factory.mktemp("outage-api"))}
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHAPE_TRANSFER_")}
    env.update({f"SHAPE_TRANSFER_{k.upper()}": str(v)
                for k, v in {**values, "storage_dir": tmp_path_factory.mktemp("outage-worker")}.items()})
    pool = WorkerPool(env, tmp_path_factory.mktemp("outage-worker-logs"))
    try:
        store.start()
        settings = Settings(**values)
        with serve(settings) as url, httpx.Client(base_url=url, timeout=60) as client:
            name = pool.start("w-outage")
            wait_for(lambda: client.get("/readyz").status_code == 200, 30, what=f"{name} to be ready")
            yield {"store": store, "settings": settings, "url": url, "client": client,
                   "log": pool.log_dir / f"{name}.log", "redis": Redis.from_url(settings.redis_url)}
    finally:
        pool.stop_all()
        store.stop()


class Poller(threading.Thread):
    """GET status and list, alternately every 0.1 s until stopped: each answer's (HTTP status, JSON body)."""

    def __init__(self, url: str, job_id: str):
        super().__init__(daemon=True)
        self.url, self.job_id, self.answers, self.done = url, job_id, [], threading.Event()
        self.start()

    def run(self):
        with httpx.Client(base_url=self.url, timeout=30) as client:
            while not self.done.is_set():
                for path in (f"/v1/jobs/{self.job_id}", "/v1/jobs"):
                    r = client.get(path)  # a reset, a cut body, a plain-text 500 raise: the thread ends
                    self.answers.append((r.status_code, r.json()))
                time.sleep(0.1)

    def stop(self) -> list[tuple[int, dict]]:
        self.done.set()
        self.join(60)
        assert not self.is_alive() and self.answers, "the poller died (a connection reset or a body cut short?)"
        return self.answers


def read_events(url: str, job_id: str, out: list) -> None:
    """The job's /events stream read to its end into ``out``: (event, data) pairs."""
    event = None
    with httpx.stream("GET", f"{url}/v1/jobs/{job_id}/events", timeout=30) as r:
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                out.append((event, json.loads(line[6:])))


def assert_not_ready(r: httpx.Response) -> None:
    """A 503 in the ErrorResponse shape, code not_ready, naming the store."""
    assert r.status_code == 503 and r.headers["content-type"] == "application/json", (r.status_code, r.text)
    assert r.json()["detail"]["code"] == "not_ready" and "job store is unavailable" in r.json()["detail"]["reason"]


def ended(client: httpx.Client, job_id: str) -> dict | None:
    """The job's status once it is terminal (a 503 meanwhile is an answer too: the store may still be starting)."""
    r = client.get(f"/v1/jobs/{job_id}")
    return r.json() if r.status_code == 200 and RANK[r.json()["status"]] == 2 else None


def test_a_store_outage_mid_job_answers_503_and_the_job_finishes_after(outage, case_files):
    client, store, settings = outage["client"], outage["store"], outage["settings"]
    job = submit(client, case_files, max_iterations=ITERATIONS, min_iterations=ITERATIONS)["id"]

    def progress() -> dict:  # from Redis, which stays up: what the job does while the API cannot read its record
        return Job.fetch(job, connection=outage["redis"]).meta.get("progress") or {}
    wait_for(lambda: progress().get("phase") == "solving" and progress()["iteration"] >= 2, 60, 0.02,
             what="the job to be solving")
    poller, events = Poller(outage["url"], job), []
    stream = threading.Thread(target=read_events, args=(outage["url"], job, events), daemon=True)
    stream.start()
    wait_for(lambda: events, 10, 0.02, what="the events stream's first event")

    began = utcnow()
    store.kill()
    assert progress()["phase"] == "solving", "the solve ended before the outage began: nothing would meet it"
    assert_not_ready(client.get(f"/v1/jobs/{job}"))
    assert_not_ready(client.get("/v1/jobs"))
    assert_not_ready(client.post("/v1/jobs", files=upload(case_files)))
    assert not list((settings.storage_dir / "incoming").iterdir())  # the refused upload's staging removed
    ready = client.get("/readyz")
    assert ready.status_code == 503 and not ready.json()["storage"] and ready.json()["redis"], ready.text
    stream.join(30)
    assert events[-1][0] == "error" and events[-1][1]["code"] == "not_ready", events[-3:]
    # the solve went on through failed progress writes; its result writes now wait for the store
    wait_for(lambda: progress().get("phase") == "writing", OUTAGE_S + 120, 0.1, what="the job's writing phase")
    time.sleep(max(0.0, OUTAGE_S - (utcnow() - began).total_seconds()))

    restarted = utcnow()
    store.start()  # same ports, same data
    back = time.monotonic()
    wait_for(lambda: client.get("/readyz").status_code == 200, 10, 0.1, what="/readyz after the store is back")
    ready_s = time.monotonic() - back
    done = wait_for(lambda: ended(client, job), 60, what="the job to end")
    answers = poller.stop()

    assert done["status"] == "finished" and done["attempts"] == 1, done
    record = JobRecord.model_validate_json(store.client.get_object(
        Bucket=settings.s3_bucket, Key=f"{settings.s3_prefix}jobs/{job}/job.json")["Body"].read())
    assert record.started_at < began and record.finished_at > restarted, (began, restarted, record)
    assert client.get(f"/v1/jobs/{job}/energy").json()["complete"]
    assert client.get(f"/v1/jobs/{job}/result.glb").status_code == 200
    assert ready_s < 5, f"/readyz ready {ready_s:.1f} s after the store answered"

    outage_answers = [body for status, body in answers if status != 200]
    assert outage_answers and all(status in (200, 503) for status, _ in answers), {s for s, _ in answers}
    assert all(body["detail"]["code"] == "not_ready" for body in outage_answers)
    statuses = [body["status"] for status, body in answers if status == 200 and "status" in body]
    assert [RANK[s] for s in statuses] == sorted(RANK[s] for s in statuses), statuses
    log = outage["log"].read_text()
    assert "partial energies not written" in log and "trying again in" in log, log[-3000:]


def test_an_unreachable_store_is_answered_at_once_and_waited_out_by_a_worker(service_values):
    """The API's storage gives up within botocore's own retries; a worker's waits storage_retry_s, then says so;
    a best-effort write (the partial energy.json) is tried once even in a worker; /readyz's check is cached."""
    from jobstore.backends import open_storage
    from jobstore.settings import Settings
    settings = Settings(**{**service_values, "storage": "s3", "s3_endpoint_url": f"http://127.0.0.1:{free_port()}",
                           "s3_access_key_id": "k", "s3_secret_access_key": "s", "storage_retry_s": 2})
    api, worker = open_storage(settings), open_storage(settings, patient=True)
    for operation, limit_s in ((lambda: api.read_record(JOB), 1.0),
                               (lambda: worker.best_effort().write_json(JOB, "energy.json", {}), 1.0)):
        t0 = time.monotonic()
        with pytest.raises(StorageUnavailable, match="EndpointConnectionError"):
            operation()
        assert time.monotonic() - t0 < limit_s
    t0 = time.monotonic()
    with pytest.raises(StorageUnavailable, match="after 2 s of retries, storage_retry_s"):
        worker.write_file(JOB, "result.glb", b"glb")
    assert 2 <= time.monotonic() - t0 < 4
    assert api.check().startswith("the object store is unavailable (EndpointConnectionError")
    t0 = time.monotonic()
    assert api.check() is not None and time.monotonic() - t0 < 0.01  # the cached answer: no second request


@pytest.mark.parametrize("status, code, outage", [(500, "InternalError", True), (503, "SlowDown", True),
                                                  (404, "NoSuchKey", False), (403, "AccessDenied", False)])
def test_only_a_5xx_answer_is_an_outage(status, code, outage):
    """A 5xx may pass (the store restarting, throttling); a 4xx is the request's own fault, and stays an error."""
    assert is_outage(ClientError({"Error": {"Code": code}, "ResponseMetadata": {"HTTPStatusCode": status}},
                                 "GetObject")) is outage
