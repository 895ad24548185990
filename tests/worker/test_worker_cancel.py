"""Cancelling: a queued job never runs; a running one stops within seconds and is not retried."""
import time

from rq import Worker

from service_helpers import submit, wait_for, wait_status


def test_cancel_queued_and_running_jobs(client, one_worker, case_files, settings):
    from jobstore.queue import JobQueue
    queue = JobQueue(settings)
    running = submit(client, case_files, max_iterations=400, min_iterations=400)
    waiting = submit(client, case_files, max_iterations=400, min_iterations=400)

    seen = []

    def iterating():
        body = client.get(f"/v1/jobs/{running['id']}").json()
        if body["progress"]:
            seen.append(body["progress"]["iteration"])
        return body if body["status"] == "running" and body["progress"]["iteration"] >= 5 else None
    wait_for(iterating, 60, interval=0.05, what="the first job to iterate")
    assert len(set(seen)) >= 2 and seen == sorted(seen)  # progress observed increasing while it ran

    queued = client.get(f"/v1/jobs/{waiting['id']}").json()
    assert queued["status"] == "queued" and queued["queue_position"] == 0
    r = client.delete(f"/v1/jobs/{waiting['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"

    start = time.monotonic()
    r = client.delete(f"/v1/jobs/{running['id']}")
    assert r.status_code == 202 and r.json()["cancel_requested"]
    done = wait_status(client, running["id"], {"cancelled", "finished", "failed"}, timeout=10)
    assert done["status"] == "cancelled", done
    wait_for(lambda: Worker.find_by_key(Worker.redis_worker_namespace_prefix + one_worker.main, connection=queue.redis).get_state() == "idle", 10,
             what="the worker to be idle again")
    stopped_after = time.monotonic() - start
    assert stopped_after < 3, f"the worker took {stopped_after:.1f} s to stop"
    assert done["iterations"] is None and done["finished_at"]

    time.sleep(2 * settings.worker_maintenance_interval_s + settings.worker_heartbeat_grace_s)
    for job in (running, waiting):
        again = client.get(f"/v1/jobs/{job['id']}").json()
        assert again["status"] == "cancelled" and again["attempts"] <= 1  # never retried, never run again
        assert client.delete(f"/v1/jobs/{job['id']}").status_code == 200
        assert client.get(again["links"]["result_glb"]).status_code == 409


def test_a_finished_job_cannot_be_cancelled(client, one_worker):
    r = client.post("/v1/jobs", data={"example": "step_contact_free", "options": '{"max_iterations": 1}'})
    done = wait_status(client, r.json()["id"], {"finished"})
    r = client.delete(done["links"]["self"])
    assert r.status_code == 409 and r.json()["detail"]["code"] == "conflict"


def test_purge_removes_a_finished_job_and_refuses_a_live_one(client, one_worker, settings):
    """DELETE ?purge=true: a finished job and its files go (then 404, and off the list); a live job is
    refused until cancelled; a job re-solved from the purged one still has its inputs."""
    r = client.post("/v1/jobs", data={"example": "step_contact_free", "options": '{"max_iterations": 1}'})
    done = wait_status(client, r.json()["id"], {"finished"})
    again = client.post("/v1/jobs", data={"from_job": done["id"], "options": '{"max_iterations": 1}'})
    assert again.status_code == 202, again.text
    long = client.post("/v1/jobs", data={"example": "hands_on_hips_thin_to_big",
                                          "options": '{"max_iterations": 500, "min_iterations": 500}'}).json()
    live = client.delete(long["links"]["self"], params={"purge": "true"})
    assert live.status_code == 409 and "cancel it" in live.json()["detail"]["reason"]
    assert client.delete(long["links"]["self"]).status_code in (200, 202)
    r = client.delete(done["links"]["self"], params={"purge": "true"})
    assert r.status_code == 204
    assert client.get(done["links"]["self"]).status_code == 404
    assert not (settings.storage_dir / "jobs" / done["id"]).exists()
    assert done["id"] not in [j["id"] for j in client.get("/v1/jobs", params={"limit": 100}).json()["jobs"]]
    assert wait_status(client, again.json()["id"], {"finished", "failed"})["status"] == "finished"
