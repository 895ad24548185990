"""A worker SIGKILLed mid-job: the job is retried and finishes, or fails with a reason; never stuck running."""
import hashlib
import os
import time
from pathlib import Path

import httpx

from jobstore.storage import Storage, new_job_id
from service_helpers import alive, children, serve, submit, wait_for, wait_status


def running_at(client, job_id: str, iteration: int) -> dict:
    def check():
        body = client.get(f"/v1/jobs/{job_id}").json()
        assert body["status"] in ("queued", "running"), body
        p = body["progress"]
        return body if body["status"] == "running" and p and p["iteration"] >= iteration else None
    return wait_for(check, 60, what=f"job {job_id} to reach iteration {iteration}")


def digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_killed_worker_job_is_retried_and_finishes(client, one_worker, case_files, settings):
    earlier = submit(client, case_files, max_iterations=3)
    wait_status(client, earlier["id"], {"finished"})
    earlier_folder = Path(settings.storage_dir) / "jobs" / earlier["id"]
    earlier_files = digests(earlier_folder)

    spare = one_worker.start("w-spare")
    wait_for(lambda: len(one_worker.alive()) == 2, 10)
    job = submit(client, case_files, max_iterations=60, min_iterations=60)
    running = running_at(client, job["id"], 3)
    victim = running["worker"]
    survivor = ({one_worker.main, spare} - {victim}).pop()
    victim_pid = one_worker.procs[victim].pid
    horses = children(victim_pid)
    assert len(horses) == 1, "the worker should be running the job in one forked work horse"

    one_worker.kill(victim)
    # the work horse must not outlive its worker (PR_SET_PDEATHSIG), or it would race the retry
    wait_for(lambda: not alive(horses[0]), 5, what="the orphaned work horse to die")

    done = wait_status(client, job["id"], {"finished", "failed"}, timeout=90)
    assert done["status"] == "finished", done
    assert done["attempts"] == 2 and done["worker"] == survivor and done["iterations"] == 60
    assert client.get(done["links"]["result_glb"]).status_code == 200
    # earlier results are untouched and still served
    assert digests(earlier_folder) == earlier_files
    assert client.get(f"/v1/jobs/{earlier['id']}").json()["status"] == "finished"


def test_killed_worker_without_retries_fails_with_a_reason(client, one_worker, case_files, settings):
    """retries=0 and no other worker left: the API itself notices the dead worker and fails the job."""
    with serve(settings.model_copy(update={"retries": 0})) as no_retry_url:
        job_id = submit(httpx.Client(base_url=no_retry_url), case_files, max_iterations=300, min_iterations=300)["id"]
    running_at(client, job_id, 2)
    one_worker.kill(one_worker.main)
    done = wait_status(client, job_id, {"finished", "failed"}, timeout=30)
    assert done["status"] == "failed" and done["attempts"] == 1
    assert "stopped responding (killed or lost)" in done["error"] and "no retries left" in done["error"]
    assert client.get(done["links"]["result_glb"]).status_code == 409


def test_stale_staging_folders_are_swept_and_fresh_ones_kept(tmp_path):
    """An API that died mid-upload leaves incoming/<id>; the next start removes it once it is old, never a
    younger one (another API's upload in flight)."""
    storage = Storage(tmp_path)
    old, fresh = storage.staging_dir(new_job_id()), storage.staging_dir(new_job_id())
    hour_ago = time.time() - 7200
    os.utime(old, (hour_ago, hour_ago))
    assert storage.sweep_incoming(3600) == [old.name]
    assert not old.exists() and fresh.exists()
