"""Contact groups through the real service: listed at submit, measured once finished, validated before
queueing, and a re-solve of a finished job (from_job) that reuses its inputs and starts from its result."""
import json
import shutil

import numpy as np

from service_helpers import REPO, submit, wait_status
from solver.io.meshes import read_mesh
from service_helpers import cli

CASE = "hand_on_belly"
GROUPS = ["belly~forearm_l:0", "belly~hand_l:0", "foot_l~ground:0", "foot_r~ground:0"]
SEQUENCE = "walk_thin_to_big"


def test_contacts_listed_measured_and_a_group_dropped_in_a_warm_re_solve(client, one_worker, api_url,
                                                                          service_env, tmp_path):
    r = client.post("/v1/jobs", data={"example": CASE, "options": json.dumps({"max_iterations": 6})})
    assert r.status_code == 202, r.text
    cold = r.json()
    early = client.post("/v1/jobs", data={"from_job": cold["id"]})  # the cold job has not finished yet
    assert early.status_code == 409 and early.json()["detail"]["field"] == "from_job", early.text

    listed = client.get(cold["links"]["contacts"]).json()  # before any solve
    assert listed["measured"] is False and [g["id"] for g in listed["groups"]] == GROUPS
    assert all(g["held"] and g["vertices"] > 0 and g["kept_fraction"] is None for g in listed["groups"])
    assert {g["kind"] for g in listed["groups"]} == {"pose", "ground"}

    done = wait_status(client, cold["id"], {"finished", "failed"})
    assert done["status"] == "finished", done
    measured = client.get(cold["links"]["contacts"]).json()
    assert measured["measured"] is True and measured["groups"] == done["contact_groups"]
    assert all(0.0 <= g["kept_fraction"] <= 1.0 for g in measured["groups"])

    # the same pose again, the forearm's contact dropped, warm from the cold result, by the command line
    env = {**service_env, "PYTHONPATH": str(REPO), "SHAPE_TRANSFER_URL": api_url}
    options = {"contacts": {"drop": ["belly~forearm_l"]}, "snapshot_iterations": [0], "restart_max_iterations": 3}
    run = cli(["submit", "--from-job", cold["id"], "--options", json.dumps(options), "--max-iters", "20",
               "--wait", "--out", str(tmp_path / "warm.glb")], env, tmp_path)
    assert run.returncode == 0, run.stderr
    warm = client.get(f"/v1/jobs/{run.stdout.split('job ')[1].split()[0]}").json()
    assert warm["status"] == "finished" and warm["from_job"] == cold["id"] and warm["example"] == CASE
    assert warm["options"]["max_iterations"] == 20 and warm["options"]["up"] == cold["options"]["up"]
    assert warm["iterations"] <= 3 == warm["progress"]["max_iterations"]  # a re-solve's own cap
    assert warm["options"]["min_iterations"] == cold["options"]["min_iterations"]  # the rest carried over
    held = {g["id"]: g["held"] for g in warm["contact_groups"]}
    assert held == {**dict.fromkeys(GROUPS, True), "belly~forearm_l:0": False}
    # its iteration 0 is the cold job's result: it started there, not from source_pose
    start = read_mesh(client.get(f"/v1/jobs/{warm['id']}/snapshots/0.glb").content, "0.glb")[0]
    earlier = read_mesh(client.get(cold["links"]["result_ply"]).content, "r.ply")[0]
    pose = read_mesh(client.get(cold["links"]["inputs"]["source_pose"]).content, "p.glb")[0]
    assert np.abs(start - earlier).max() < 1e-5 < np.abs(start - pose).max()


def test_from_job_of_uploads_outlives_the_earlier_job(client, one_worker, case_files, settings):
    from jobstore.storage import Storage
    cold = submit(client, case_files, max_iterations=2)
    wait_status(client, cold["id"], {"finished"})
    r = client.post("/v1/jobs", data={"from_job": cold["id"],
                                      "options": json.dumps({"restart_max_iterations": 1, "restart_min_iterations": 1})})
    assert r.status_code == 202, r.text
    # its inputs are its own (shared files, not references): the earlier job's folder can go
    shutil.rmtree(Storage(settings.storage_dir).job_dir(cold["id"]))
    warm = wait_status(client, r.json()["id"], {"finished", "failed"})
    assert warm["status"] == "finished" and warm["from_job"] == cold["id"] and warm["iterations"] == 1, warm
    assert client.get(warm["links"]["inputs"]["source_pose"]).status_code == 200
    assert client.get(f"/v1/jobs/{cold['id']}").status_code == 404


def test_unknown_groups_and_bad_from_job_are_refused_before_queueing(client, settings):
    from jobstore.storage import Storage
    storage = Storage(settings.storage_dir)
    before = set(storage.job_ids())

    def refused(data, files=None):
        r = client.post("/v1/jobs", data=data, files=files)
        return r.status_code, r.json()["detail"]

    status, detail = refused({"example": CASE, "options": json.dumps({"contacts": {"drop": ["belly~forarm_l"]}})})
    assert status == 422 and detail["field"] == "options.contacts.drop" and detail["code"] == "invalid_options"
    assert "'belly~forarm_l'" in detail["reason"] and "belly~forearm_l:0" in detail["reason"]
    status, detail = refused({"example": CASE, "options": json.dumps({"contacts": {"keep": ["hand_l~nose:3"]}})})
    assert status == 422 and detail["field"] == "options.contacts.keep" and "hand_l~nose:3" in detail["reason"]
    status, detail = refused({"from_job": "20000101T000000-0000000000"})
    assert status == 404 and detail["field"] == "from_job"
    status, detail = refused({"from_job": "20000101T000000-0000000000", "example": CASE})
    assert status == 422 and detail["field"] == "from_job" and "example" in detail["reason"]
    status, detail = refused({"from_job": "20000101T000000-0000000000"},
                             files={"source_pose": ("pose.obj", b"v 0 0 0\n")})
    assert status == 422 and detail["field"] == "from_job" and "source_pose" in detail["reason"]
    assert set(storage.job_ids()) == before and not any(storage.incoming.iterdir())

    # a sequence job has no one contact listing and is not re-solved from a result (its record written here:
    # a queued sequence would keep the worker busy with its chunks)
    from jobstore.records import JobRecord
    from jobstore.storage import new_job_id, utcnow
    seq = JobRecord(id=new_job_id(), created_at=utcnow(), status="cancelled", example=SEQUENCE, kind="sequence",
                    sequence={"frames": 2, "fps": 30.0, "chunks": []})
    storage.job_dir(seq.id).mkdir(parents=True)
    storage.write_record(seq)
    assert client.get(f"/v1/jobs/{seq.id}").json()["links"]["contacts"] is None
    r = client.get(f"/v1/jobs/{seq.id}/contacts")
    assert r.status_code == 409 and "sequence" in r.json()["detail"]["reason"]
    status, detail = refused({"from_job": seq.id})
    assert status == 422 and detail["field"] == "from_job" and "sequence" in detail["reason"]
