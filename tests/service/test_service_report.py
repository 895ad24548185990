"""GET /v1/jobs/{id}/report.json: a finished job's quality report, named for a download; 409 before, 404 unknown."""
import json

from service_helpers import wait_status


def test_the_report_of_a_finished_job(client, one_worker):
    # the one worker busy with a long job first: the second is read while surely queued
    ahead = client.post("/v1/jobs", data={"example": "step_contact_free",
                                          "options": json.dumps({"max_iterations": 5000, "min_iterations": 5000})})
    r = client.post("/v1/jobs", data={"example": "hand_on_belly",
                                      "options": json.dumps({"max_iterations": 3, "min_iterations": 3})})
    assert ahead.status_code == 202 and r.status_code == 202, r.text
    job = r.json()
    assert job["links"]["report"] == f"/v1/jobs/{job['id']}/report.json"
    early = client.get(job["links"]["report"])
    assert early.status_code == 409 and early.json()["detail"]["code"] == "conflict", early.text
    assert client.delete(f"/v1/jobs/{ahead.json()['id']}").status_code in (200, 202)

    status = wait_status(client, job["id"], {"finished", "failed"}, 60)
    assert status["status"] == "finished", status
    r = client.get(job["links"]["report"])
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert r.headers["content-disposition"] == f'attachment; filename="hand_on_belly-{job["id"]}-report.json"'
    report = r.json()
    assert report["quality"] == status["quality"] and report["iterations"] == status["iterations"] == 3
    assert {g["id"] for g in report["contact_groups"]} == {g["id"] for g in status["contact_groups"]}
    assert client.get("/v1/jobs/20990101T000000-0000000000/report.json").status_code == 404
