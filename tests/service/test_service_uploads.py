"""Bad submissions get a 4xx naming the field and the reason, and nothing is stored or queued."""
import json
import socket
from urllib.parse import urlsplit

import numpy as np
import pytest

from service_helpers import upload


def job_traces(settings) -> dict[str, set[str]]:
    """Every job id the deployment holds, by where: RQ's job records, queue and started registry, the job
    list's index, the job folders, and the upload folders being staged."""
    from rq.registry import StartedJobRegistry

    from jobstore.index import JobIndex
    from jobstore.queue import JobQueue
    from jobstore.storage import Storage
    queue, storage = JobQueue(settings), Storage(settings.storage_dir)
    redis, prefix = queue.redis, JobIndex(queue.redis, settings.queue_name).prefix
    return {"rq jobs": {k.decode().split(":")[2] for k in redis.scan_iter("rq:job:*")},
            "queued": set(queue.queue.get_job_ids()),
            "started": set(StartedJobRegistry(queue=queue.queue).get_job_ids()),
            "index": {m.decode() for k in redis.scan_iter(f"{prefix}:owner:*") for m in redis.zrange(k, 0, -1)},
            "job folders": set(storage.job_ids()),
            "uploads": {p.name for p in storage.incoming.iterdir()} if storage.incoming.exists() else set()}


@pytest.fixture
def nothing_queued(settings):
    """Asserts after the test that its own submissions left no job anywhere: the ids that appeared during the
    test, not global counts, which an earlier test's job (still moving from queue to worker to finished, or
    its folder removed by retention) changes whatever this test did."""
    before = set().union(*job_traces(settings).values())  # (a job moving between places is no new one)
    yield
    after = job_traces(settings)
    assert {where: ids - before for where, ids in after.items() if ids - before} == {}


def obj_lines(files, field="source_pose") -> list[bytes]:
    return files[field].read_bytes().splitlines(keepends=True)


def refused(client, files, replace=None, data=None, status=422):
    r = client.post("/v1/jobs", files=upload(files, replace), data=data or {})
    assert r.status_code == status, r.text
    return r.json()["detail"]


def test_mismatched_vertex_counts(client, case_files, nothing_queued):
    lines = obj_lines(case_files) + [b"v 0 0 0\n"]
    d = refused(client, case_files, {"source_pose": ("pose.obj", b"".join(lines))})
    assert d["field"] == "source_pose" and d["file"] == "pose.obj"
    n = sum(line.startswith(b"v ") for line in lines)
    assert d["reason"] == f"{n} vertices, source_rest has {n - 1}"


def test_control_characters_are_not_kept_in_a_file_name(client, case_files, nothing_queued):
    """A NUL, a terminal escape and a bidi override in the uploaded name: the name the API stores and answers
    with has none of them."""
    lines = obj_lines(case_files) + [b"v 0 0 0\n"]
    parts = upload(case_files, {"source_pose": ("po\x00se\x1b[31m\u202e.obj".encode(), b"".join(lines))})
    body = b"".join(b'--cut\r\nContent-Disposition: form-data; name="%s"; filename="%s"\r\n\r\n%s\r\n'
                    % (field.encode(), name if isinstance(name, bytes) else name.encode(), data)
                    for field, (name, data) in parts.items()) + b"--cut--\r\n"  # (httpx would escape the NUL)
    r = client.post("/v1/jobs", content=body, headers={"content-type": "multipart/form-data; boundary=cut"})
    assert r.status_code == 422, r.text
    d = r.json()["detail"]
    assert d["field"] == "source_pose" and d["file"] == "pose[31m.obj"


def test_a_non_mesh_file(client, case_files, nothing_queued):
    d = refused(client, case_files, {"target_rest": ("target.ply", b"%PDF-1.4 certainly not a mesh\n" * 20)})
    assert d["field"] == "target_rest" and d["file"] == "target.ply" and "PLY" in d["reason"]
    d = refused(client, case_files, {"source_rest": ("notes.txt", b"hello")})
    assert d["field"] == "source_rest" and "unsupported mesh format '.txt'" in d["reason"]


def test_a_truncated_glb(client, case_files, nothing_queued):
    data = case_files["target_rest"].read_bytes()
    d = refused(client, case_files, {"target_rest": ("target.glb", data[: len(data) // 2])})
    assert d["field"] == "target_rest" and d["file"] == "target.glb" and "GLB" in d["reason"]


def test_nan_coordinates(client, case_files, nothing_queued):
    lines = obj_lines(case_files)
    first = next(i for i, line in enumerate(lines) if line.startswith(b"v "))
    lines[first + 7] = b"v nan 0.5 0.1\n"
    d = refused(client, case_files, {"source_pose": ("pose.obj", b"".join(lines))})
    assert d["field"] == "source_pose" and d["reason"].startswith("vertex 7 has a non-finite coordinate")


def test_segmentation_of_the_wrong_length(client, case_files, nothing_queued):
    seg = json.loads(case_files["segmentation"].read_text())
    seg["labels"] = seg["labels"][:-5]
    d = refused(client, case_files, {"segmentation": ("seg.json", json.dumps(seg).encode())})
    assert d["field"] == "segmentation" and d["file"] == "seg.json"
    assert str(len(seg["labels"])) in d["reason"] and str(len(seg["labels"]) + 5) in d["reason"]


def test_an_oversized_file_is_refused_while_streaming(client, case_files, settings, nothing_queued):
    big = case_files["source_pose"].read_bytes() + b"# padding\n" * (settings.max_upload_bytes // 10)
    d = refused(client, case_files, {"source_pose": ("pose.obj", big)}, status=413)
    assert d["code"] == "too_large" and d["field"] == "source_pose" and d["file"] == "pose.obj"
    assert str(settings.max_upload_bytes) in d["reason"]


def test_an_oversized_request_is_refused_before_reading(api_url, settings, nothing_queued):
    """A Content-Length over the cap is answered 413 at once, without waiting for (or reading) the body."""
    host, port = urlsplit(api_url).hostname, urlsplit(api_url).port
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(f"POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\nContent-Type: multipart/form-data; boundary=b\r\n"
                  f"Content-Length: {settings.max_request_bytes + 1}\r\n\r\n".encode())
        answer = b""
        while not answer.endswith(b"}"):
            chunk = s.recv(65536)
            if not chunk:
                break
            answer += chunk
    answer = answer.decode()
    assert answer.startswith("HTTP/1.1 413") and "request body" in answer


@pytest.mark.parametrize("options, field, reason", [
    ({"max_iterations": 0}, "options.max_iterations", "greater than or equal to 1"),
    ({"no_such_option": 1}, "options.no_such_option", "Extra inputs are not permitted"),
    ({"preset": "fastest"}, "options.preset", "unknown preset 'fastest'"),
    ({"up": "w"}, "options.up", "Input should be"),
    ("[1, 2]", "options", "must be a JSON object"),
    ("{not json", "options", "not valid JSON"),
])
def test_invalid_options(client, case_files, options, field, reason, nothing_queued):
    text = options if isinstance(options, str) else json.dumps(options)
    d = refused(client, case_files, data={"options": text})
    assert d["code"] == "invalid_options" and d["field"] == field and reason in d["reason"], d


def test_missing_and_unknown_fields(client, case_files, nothing_queued):
    files = {k: v for k, v in case_files.items() if k != "target_rest"}
    d = refused(client, files)
    assert d["field"] == "target_rest" and "missing" in d["reason"]
    d = refused(client, case_files, {"texture": ("t.png", b"png")}, status=400)
    assert d["field"] == "texture" and "unknown form field" in d["reason"]
    r = client.post("/v1/jobs", data={"example": "no_such_case"})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "example"
    r = client.post("/v1/jobs", json={"example": "x"})
    assert r.status_code == 415


def test_faces_of_another_template(client, case_files, nothing_queued):
    # source_pose must share source_rest's template (target_rest may have a mesh of its own: fitted first)
    from solver.io.meshes import mesh_bytes, read_mesh
    V, F = read_mesh(case_files["source_pose"])
    F = np.roll(F, 1, axis=0)
    d = refused(client, case_files, {"source_pose": ("pose.glb", mesh_bytes(V, F, "glb"))})
    assert d["field"] == "source_pose" and "share one template" in d["reason"]
