"""The job list's index (a Redis sorted set per owner) and the retention sweep, each on a deployment of its own
(its own storage folder and queue on the session's real Redis), so counts and removals are exactly its jobs."""
import json
import os
import time

import httpx
import pytest

from service_helpers import EXAMPLE, WorkerPool, serve, wait_for, wait_status

QUICK = json.dumps({"max_iterations": 2})


def submit_example(client: httpx.Client) -> str:
    r = client.post("/v1/jobs", data={"example": EXAMPLE, "options": QUICK})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def listed(client: httpx.Client, **params) -> dict:
    r = client.get("/v1/jobs", params=params)
    assert r.status_code == 200, r.text
    return r.json()


@pytest.fixture
def deployment(settings, tmp_path):
    """Settings of a fresh deployment: empty storage folder, a queue no session worker listens to."""
    return settings.model_copy(update={"storage_dir": tmp_path / "storage",
                                       "queue_name": f"{settings.queue_name}-{tmp_path.name}"})


def test_job_list_is_served_from_the_index_newest_first_by_owner(deployment):
    from jobstore.queue import JobQueue
    with serve(deployment.model_copy(update={"api_keys": ["key-alice", "key-bob"]})) as url:
        alice = httpx.Client(base_url=url, headers={"X-API-Key": "key-alice"}, timeout=60)
        bob = httpx.Client(base_url=url, headers={"X-API-Key": "key-bob"}, timeout=60)
        mine = [submit_example(alice) for _ in range(4)]
        theirs = submit_example(bob)

        first = listed(alice, limit=3)
        assert [j["id"] for j in first["jobs"]] == mine[::-1][:3] and first["total"] == 4
        assert first["next"] == "/v1/jobs?limit=3&offset=3"
        second = alice.get(first["next"]).json()
        assert [j["id"] for j in second["jobs"]] == [mine[0]] and second["next"] is None
        assert [j["id"] for j in listed(bob)["jobs"]] == [theirs]  # tenants see only their own

        assert alice.delete(f"/v1/jobs/{mine[1]}").json()["status"] == "cancelled"
        assert alice.delete(f"/v1/jobs/{mine[1]}", params={"purge": "true"}).status_code == 204
        remaining = [mine[3], mine[2], mine[0]]
        assert [j["id"] for j in listed(alice)["jobs"]] == remaining
        assert listed(alice)["total"] == 3

        # an index Redis has lost (or jobs from before it existed) is rebuilt from the job folders
        redis = JobQueue(deployment).redis
        keys = list(redis.scan_iter(f"shape-transfer:{deployment.queue_name}:jobs:*"))
        assert len(keys) == 3  # alice's set, bob's set, the marker
        redis.delete(*keys)
        assert [j["id"] for j in listed(alice)["jobs"]] == remaining
        assert [j["id"] for j in listed(bob)["jobs"]] == [theirs]

        # an entry whose folder went away by hand is dropped from the list
        os.remove(deployment.storage_dir / "jobs" / mine[2] / "job.json")
        assert [j["id"] for j in listed(alice)["jobs"]] == [mine[3], mine[0]]
        assert listed(alice)["total"] == 2


def test_retention_sweep_removes_ended_jobs_and_never_live_ones(deployment, service_env, tmp_path):
    """Retention 1.5 s, swept every 0.2 s: a cancelled job goes with its folder and list entry, a queued one
    (older than the retention, but live) stays; once a worker has run it, it goes 1.5 s after it finished."""
    short = deployment.model_copy(update={"retention_hours": 1.5 / 3600, "retention_sweep_interval_s": 0.2})
    jobs_dir = short.storage_dir / "jobs"
    with serve(short) as url, httpx.Client(base_url=url, timeout=60) as client:
        cancelled, live = submit_example(client), submit_example(client)
        assert client.delete(f"/v1/jobs/{cancelled}").json()["status"] == "cancelled"
        wait_for(lambda: not (jobs_dir / cancelled).exists(), 10, what="the cancelled job to be swept")
        assert client.get(f"/v1/jobs/{cancelled}").status_code == 404
        time.sleep(1.0)  # several more sweeps: the queued job, now older than the retention, is live
        assert client.get(f"/v1/jobs/{live}").json()["status"] == "queued"
        assert [j["id"] for j in listed(client)["jobs"]] == [live] and (jobs_dir / live / "inputs").is_dir()

        env = {**service_env, "SHAPE_TRANSFER_STORAGE_DIR": str(short.storage_dir),
               "SHAPE_TRANSFER_QUEUE_NAME": short.queue_name}
        pool = WorkerPool(env, tmp_path)
        try:
            pool.start("retention")
            done = wait_status(client, live, {"finished", "failed"}, timeout=60)
            assert done["status"] == "finished", done
            wait_for(lambda: not (jobs_dir / live).exists(), 10, what="the finished job to be swept")
        finally:
            pool.stop_all()
        assert client.get(f"/v1/jobs/{live}").status_code == 404
        assert listed(client) == {"jobs": [], "total": 0, "limit": 20, "offset": 0, "next": None}
