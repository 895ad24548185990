"""The HTTP error paths around a job's life (issue 31): what a queued or failed job has not (energy, highlights,
snapshots: 409), the events of a job already failed or cancelled (one ``done`` event), a result format no job
has, purging an id no job has, and a running job cancelled twice. Every error answers ErrorResponse: the status,
``detail.code`` and a ``detail.reason`` that says why.

The failed job fails for real, in the worker: its stored input is emptied while it waits behind a running job,
as a disk that lost the file would leave it.
"""
import json

import httpx

from jobstore.storage import Storage
from service_helpers import submit, wait_status

LONG = {"max_iterations": 400, "min_iterations": 400}


def assert_error(r: httpx.Response, status: int, code: str, *words: str) -> None:
    """``r`` is ErrorResponse ``status``, ``code``, its reason holding each of ``words``."""
    assert r.status_code == status, (r.status_code, r.text)
    detail = r.json()["detail"]
    assert detail["code"] == code and all(w in detail["reason"] for w in words), detail


def assert_nothing_yet(client: httpx.Client, job_id: str, status: str) -> None:
    """Energy, highlights and snapshots of a job that never iterated: 409, saying what it is."""
    assert_error(client.get(f"/v1/jobs/{job_id}/energy"), 409, "conflict", "not started iterating")
    for view in ("highlights", "snapshots"):
        assert_error(client.get(f"/v1/jobs/{job_id}/{view}"), 409, "conflict", f"job is {status}",
                     "once it has finished")


def only_event(client: httpx.Client, job_id: str) -> tuple[str, dict]:
    """The one event (its name, its data) of the /events stream of a job already over: the stream ends at once."""
    r = client.get(f"/v1/jobs/{job_id}/events")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream"), r.text
    event, data = r.text.strip().split("\n")
    return event.removeprefix("event: "), json.loads(data.removeprefix("data: "))


def test_queued_failed_and_cancelled_jobs_answer_what_they_have_not(client, one_worker, case_files, settings):
    busy = submit(client, case_files, **LONG)  # the one worker's, so that the next job waits
    wait_status(client, busy["id"], {"running"})
    waiting = submit(client, case_files, max_iterations=1)
    assert client.get(waiting["links"]["self"]).json()["status"] == "queued"
    assert_nothing_yet(client, waiting["id"], "queued")

    storage = Storage(settings.storage_dir)
    stored = storage.read_record(waiting["id"]).files["source_pose"]
    (storage.job_dir(waiting["id"]) / "inputs" / stored).write_bytes(b"")

    first = client.delete(busy["links"]["self"])
    again = client.delete(busy["links"]["self"])  # a running job asked twice: asked, not refused
    assert first.status_code == 202 and first.json()["cancel_requested"], first.text
    assert (again.status_code, again.json()["status"]) in ((202, "running"), (200, "cancelled")), again.text
    assert again.json()["cancel_requested"]

    failed = wait_status(client, waiting["id"], {"finished", "failed", "cancelled"})
    assert failed["status"] == "failed" and "file is empty" in failed["error"], failed
    assert_nothing_yet(client, waiting["id"], "failed")
    assert_error(client.get(waiting["links"]["result_glb"]), 409, "conflict", "job is failed")
    cancelled = wait_status(client, busy["id"], {"cancelled"})
    for job in (failed, cancelled):
        event, data = only_event(client, job["id"])
        assert event == "done" and data["status"] == job["status"] and data["error"] == job["error"], data


def test_an_unknown_result_format_and_an_unknown_id(client, one_worker):
    r = client.post("/v1/jobs", data={"example": "step_contact_free", "options": '{"max_iterations": 1}'})
    job = wait_status(client, r.json()["id"], {"finished"})
    assert_error(client.get(f"{job['links']['self']}/result.stl"), 422, "invalid_input", "glb", "usdc")
    assert_error(client.get(f"{job['links']['self']}/result.npz"), 404, "not_found", "a pose job's results are")
    unknown = "0" * len(job["id"])
    assert_error(client.delete(f"/v1/jobs/{unknown}", params={"purge": "true"}), 404, "not_found", unknown)


def test_a_non_finite_number_is_never_written_as_json(tmp_path):
    """NaN and Infinity are not JSON (a browser's JSON.parse refuses them): a record or report holding one is
    refused at the write, and nothing is left half written."""
    import pytest
    storage = Storage(tmp_path)
    job_id = "20261222T120000-0123456789"
    storage.job_dir(job_id).mkdir(parents=True)
    with pytest.raises(ValueError, match="not JSON compliant"):
        storage.write_json(job_id, "report.json", {"energy": float("nan")})
    assert not (storage.job_dir(job_id) / "report.json").exists()
