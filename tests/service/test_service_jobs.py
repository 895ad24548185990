"""A job over HTTP, end to end: it runs on a separate worker process, streams progress, and its GLB validates."""
import json

import httpx
import numpy as np

from service_helpers import EXAMPLE, gltf_report, submit, wait_status
from solver.io.meshes import read_mesh


def sse_events(client: httpx.Client, path: str) -> list[tuple[str, dict]]:
    """Every (event, data) of a Server-Sent Events stream, until the server closes it."""
    events, event = [], None
    with client.stream("GET", path, timeout=60) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                events.append((event, json.loads(line[6:])))
    return events



def test_job_runs_on_a_worker_streams_progress_and_its_glb_validates(client, one_worker, case_files, tmp_path):
    accepted = submit(client, case_files, max_iterations=25, min_iterations=25)
    job_id = accepted["id"]
    assert accepted["status"] in ("queued", "running")
    assert accepted["links"]["self"] == f"/v1/jobs/{job_id}"

    events = sse_events(client, accepted["links"]["events"])
    iterations = [data["iteration"] for event, data in events if event == "progress"]
    assert len(iterations) >= 3 and iterations == sorted(iterations) and iterations[0] < iterations[-1] <= 25
    assert all(set(data["energies"]) >= {"shape", "volume", "total"}
               for event, data in events if event == "progress" and data["phase"] == "solving")
    final_event, final = events[-1]
    assert final_event == "done" and final["status"] == "finished", final

    status = client.get(f"/v1/jobs/{job_id}").json()
    assert status["worker"] == one_worker.main  # the worker subprocess, not this test process
    assert status["progress"]["fraction"] == 1.0 and status["iterations"] == 25 and status["attempts"] == 1
    assert {"penetration", "contacts", "shape"} <= set(status["quality"])
    assert set(status["energies"]) == {"shape", "volume", "repulsion", "attraction", "total"}

    glb = client.get(status["links"]["result_glb"])
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    # named after the uploaded target and the job, so repeated downloads stay apart
    assert f'filename="target-{job_id}.glb"' in glb.headers["content-disposition"]
    (tmp_path / "result.glb").write_bytes(glb.content)
    report = gltf_report(tmp_path / "result.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["info"]["version"] == "2.0"

    V_glb, F_glb = read_mesh(glb.content, "result.glb")
    V_obj, F_obj = read_mesh(client.get(status["links"]["result_obj"]).content, "result.obj")
    V_ply, _ = read_mesh(client.get(status["links"]["result_ply"]).content, "result.ply")
    _, F_in = read_mesh(case_files["source_pose"])
    assert np.array_equal(F_glb, F_in) and np.array_equal(F_obj, F_in)  # vertex order kept
    assert np.allclose(V_glb, V_obj, atol=1e-5) and np.allclose(V_ply, V_obj, atol=1e-5)

    curves = client.get(status["links"]["energy"]).json()
    assert curves["complete"] and curves["iterations"] == list(range(26))
    assert len(curves["terms"]["total"]) == 26
    csv = client.get(status["links"]["energy"], headers={"Accept": "text/csv"})
    assert csv.headers["content-type"].startswith("text/csv")
    rows = csv.text.strip().splitlines()
    assert rows[0] == "iteration,shape,volume,repulsion,attraction,total" and len(rows) == 27
    assert client.get(status["links"]["energy"], params={"format": "csv"}).text == csv.text


def test_example_case_by_name(client, one_worker):
    examples = client.get("/v1/examples").json()["examples"]
    assert EXAMPLE in {e["name"] for e in examples} and all(e["description"] for e in examples)
    r = client.post("/v1/jobs", data={"example": EXAMPLE, "options": json.dumps({"max_iterations": 3})})
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/v1/jobs/{r.json()['id']}"
    done = wait_status(client, r.json()["id"], {"finished", "failed"})
    assert done["status"] == "finished", done
    assert done["example"] == EXAMPLE and done["options"]["up"] == "y"


def test_recent_jobs_are_paginated(client, one_worker):
    ids = [client.post("/v1/jobs", data={"example": EXAMPLE, "options": '{"max_iterations": 1}'}).json()["id"]
           for _ in range(3)]
    first = client.get("/v1/jobs", params={"limit": 2}).json()
    assert [j["id"] for j in first["jobs"]] == ids[::-1][:2] and first["total"] >= 3
    second = client.get(first["next"]).json()
    assert second["offset"] == 2 and second["jobs"][0]["id"] == ids[0]
    for job_id in ids:
        wait_status(client, job_id, {"finished"})


def test_unknown_job_is_404_with_the_error_schema(client):
    for path in ("/v1/jobs/20000101T000000-0000000000", "/v1/jobs/../../etc", "/v1/jobs/nope/result.glb"):
        r = client.get(path)
        assert r.status_code == 404, path
        assert r.json()["detail"]["code"] == "not_found"


def test_wrong_method_names_every_allowed_one_and_bad_query_values_are_error_responses(client):
    """A 405 lists every method of the path (Starlette's alone named only the first route's); a bad query
    value answers the ErrorResponse the OpenAPI document publishes for 422."""
    r = client.put("/v1/jobs/20261215T000000-0123456789")
    assert r.status_code == 405 and r.headers["allow"] == "DELETE, GET"
    assert r.json()["detail"]["code"] == "method_not_allowed"
    r = client.get("/v1/jobs", params={"limit": 0})
    assert r.status_code == 422
    assert r.json()["detail"] == {"code": "invalid_input", "field": "limit", "file": None,
                                  "reason": "Input should be greater than or equal to 1"}
    listed = client.get("/openapi.json").json()["paths"]["/v1/jobs"]["get"]["responses"]["422"]
    assert listed["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorResponse")


def test_probes(client, one_worker):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["ready"] and ready.json()["workers"] >= 1


def test_finished_jobs_outlive_their_redis_records(client, one_worker, settings):
    """Once finished, status, quality and results come from storage: Redis forgetting the job changes nothing."""
    from rq.job import Job

    from jobstore.queue import JobQueue
    from jobstore.storage import Storage
    r = client.post("/v1/jobs", data={"example": EXAMPLE, "options": '{"max_iterations": 2}'})
    done = wait_status(client, r.json()["id"], {"finished"})
    queue = JobQueue(settings)
    queue.fetch(done["id"]).delete()  # as after a Redis reset or once result_ttl_s has passed
    # the worker's heartbeat can land just after the delete and leave a hash of that one field: no job either
    queue.redis.hset(Job.key_for(done["id"]), "last_heartbeat", "2026-12-20T10:00:00.000000Z")
    again = client.get(done["links"]["self"]).json()
    assert again["status"] == "finished" and again["quality"] == done["quality"] and again["iterations"] == 2
    assert client.get(done["links"]["result_glb"]).status_code == 200
    assert client.get(done["links"]["energy"]).json()["complete"]

    # an unfinished job Redis no longer knows can never run: it is reported failed, with the reason, and that
    # answer is written to job.json first, so it is final (update_record itself refuses to reopen a record)
    storage = Storage(settings.storage_dir)
    assert storage.update_record(done["id"], status="queued").status == "finished"
    storage.write_record(storage.read_record(done["id"]).model_copy(update={"status": "queued"}))
    lost = client.get(done["links"]["self"]).json()
    assert lost["status"] == "failed" and "no record of this unfinished job" in lost["error"]
    assert storage.read_record(done["id"]).status == "failed"
