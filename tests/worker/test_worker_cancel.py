"""Cancelling: a queued job never runs; a running one stops within a few of its own iterations and is not
retried."""
import time
from datetime import datetime, timezone

from rq import Worker

from service_helpers import submit, wait_for, wait_status

# what a cancel waits for, past the throttled progress write that reads the flag and the iteration under way:
# one more iteration, and the record's write
STOP_ITERATIONS = 3
STOP_SLACK_S = 0.5


def test_cancel_queued_and_running_jobs(client, one_worker, case_files, settings):
    from jobstore.queue import JobQueue
    queue = JobQueue(settings)
    running = submit(client, case_files, max_iterations=400, min_iterations=400)
    waiting = submit(client, case_files, max_iterations=400, min_iterations=400)

    seen = []  # (iteration, the solve's elapsed_s) as its progress says

    def iterating():
        body = client.get(f"/v1/jobs/{running['id']}").json()
        if body["progress"]:
            seen.append((body["progress"]["iteration"], body["progress"]["elapsed_s"]))
        return body if body["status"] == "running" and body["progress"]["iteration"] >= 5 else None
    wait_for(iterating, 60, interval=0.05, what="the first job to iterate")
    assert len(set(seen)) >= 2 and seen == sorted(seen)  # progress observed increasing while it ran
    (first, first_s), (last, last_s) = seen[0], seen[-1]
    pace = (last_s - first_s) / (last - first)  # seconds an iteration, on the job's own clock

    queued = client.get(f"/v1/jobs/{waiting['id']}").json()
    assert queued["status"] == "queued" and queued["queue_position"] == 0
    r = client.delete(f"/v1/jobs/{waiting['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"

    asked = datetime.now(timezone.utc)
    r = client.delete(f"/v1/jobs/{running['id']}")
    assert r.status_code == 202 and r.json()["cancel_requested"]
    done = wait_status(client, running["id"], {"cancelled", "finished", "failed"}, timeout=30)
    assert done["status"] == "cancelled", done
    wait_for(lambda: Worker.find_by_key(Worker.redis_worker_namespace_prefix + one_worker.main, connection=queue.redis).get_state() == "idle", 30,
             what="the worker to be idle again")
    stopped_after = (datetime.fromisoformat(done["finished_at"]) - asked).total_seconds()  # its record's time
    limit = settings.progress_interval_s + STOP_ITERATIONS * pace + STOP_SLACK_S
    assert stopped_after < limit, f"the job stopped {stopped_after:.2f} s after the cancel ({pace:.2f} s an iteration)"
    assert done["iterations"] is None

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
