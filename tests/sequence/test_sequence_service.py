"""A sequence job through the real service: chunks on two worker processes, one assembly, an animated GLB."""
import json

import numpy as np
import pytest

from sequence_helpers import FAST, walk
from service_helpers import wait_for
from solver.io.meshes import mesh_bytes, read_mesh
from solver.options import preset_options
from solver.segmentation import load_segmentation
from solver.sequence.solve import SequenceOptions, retarget_sequence
from solver.io.sequences import npz_bytes, read_sequence
from solver.solve.transfer import prepare_template
from service_helpers import gltf_report

SEQ = dict(chunk_frames=3, chunk_overlap=1, chunk_blend=1, warm_max_iterations=2, warm_min_iterations=1)


@pytest.fixture
def two_workers(one_worker, settings) -> set[str]:
    """The names of two live workers, both idle when the test starts (so each can take a chunk)."""
    from rq import Worker

    from jobstore.queue import JobQueue
    names = {one_worker.main, one_worker.start("w-extra")}
    queue = JobQueue(settings)

    def idle():
        found = [Worker.find_by_key(Worker.redis_worker_namespace_prefix + n, connection=queue.redis) for n in names]
        return all(w is not None and w.get_state() == "idle" for w in found)
    wait_for(idle, 30, what=f"{sorted(names)} to register and be idle")
    return names


@pytest.fixture(scope="module")
def sequence_files():
    c = walk()
    return {"source_rest": ("rest.ply", mesh_bytes(c.source_rest, c.faces, "ply")),
            "target_rest": ("target.ply", mesh_bytes(c.target_rest, c.faces, "ply")),
            "segmentation": ("seg.json", json.dumps(c.segmentation).encode()),
            "source_frames": ("walk.npz", npz_bytes(c.frames[:6], c.faces, 30.0))}


def test_chunked_sequence_on_two_workers_matches_a_local_run(client, two_workers, sequence_files, tmp_path,
                                                             settings):
    r = client.post("/v1/jobs", files=sequence_files,
                    data={"options": json.dumps(FAST), "sequence": json.dumps(SEQ)})
    assert r.status_code == 202, r.text
    accepted = r.json()
    assert accepted["kind"] == "sequence" and accepted["frames"] == 6 and accepted["fps"] == 30.0
    job_id = accepted["id"]
    seen = []

    def progressed():
        s = client.get(f"/v1/jobs/{job_id}").json()
        if s["progress"] and s["status"] == "running":
            seen.append(s["progress"]["frames_done"])
        return s if s["status"] in ("finished", "failed") else None
    done = wait_for(progressed, 120, interval=0.2, what="the sequence job to finish")
    assert done["status"] == "finished", done
    # the clip's own 6 frames (the chunks solve 7: one warm-up overlap), counted once each
    assert done["progress"]["frames"] == 6 and done["progress"]["fraction"] == 1.0
    assert seen and seen == sorted(seen) and max(seen) <= 6  # progress read while it ran, never going back

    glb = client.get(f"/v1/jobs/{job_id}/result.glb")
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    (tmp_path / "seq.glb").write_bytes(glb.content)
    report = gltf_report(tmp_path / "seq.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["info"]["animationCount"] == 1
    served = read_sequence(glb.content, "seq.glb")
    assert served.frames.shape == (6, 13718, 3) and served.fps == 30.0
    npz = read_sequence(client.get(f"/v1/jobs/{job_id}/result.npz").content, "r.npz")
    zipped = read_sequence(client.get(f"/v1/jobs/{job_id}/result.zip").content, "r.zip")
    assert np.allclose(npz.frames, served.frames, atol=1e-5) and np.allclose(zipped.frames, npz.frames, atol=1e-5)
    assert client.get(f"/v1/jobs/{job_id}/result.obj").status_code == 404
    assert not (settings.storage_dir / "jobs" / job_id / "chunks").exists()  # removed once assembled
    # the filter on one worker, the last step and the measures of each chunk's frames in a job of their own
    stages = json.loads((settings.storage_dir / "jobs" / job_id / "report.json").read_text())["stages"]
    assert len(stages["chunks"]) == len(stages["finish"]) == 2
    parts = stages["chunks"] + stages["finish"] + [stages["smoothing"], stages["assembly"]]
    assert all(0 < p["cpu_seconds"] and p["worker"] for p in parts), parts
    # two chunks queued at once for two idle workers: one each
    assert {p["worker"] for p in stages["chunks"]} == two_workers, stages["chunks"]
    assert {p["worker"] for p in parts} <= two_workers
    assert done["quality"]["summary"]["penetrating_vertices"]["worst_frame"] in range(6)
    assert done["quality"]["temporal"]["foot_sliding_mm"]["max"] < 5.0

    # the same sequence solved here, one chunk after the other: the same result
    V_sr, F = read_mesh(sequence_files["source_rest"][1], "rest.ply")
    V_tr, _ = read_mesh(sequence_files["target_rest"][1], "target.ply")
    frames = read_sequence(sequence_files["source_frames"][1], "walk.npz")
    seg = load_segmentation(sequence_files["segmentation"][1], len(V_sr), F)
    local = retarget_sequence(prepare_template(V_sr, V_tr, F, seg, preset_options("default", **FAST)),
                              frames.frames, SequenceOptions(**SEQ), fps=frames.fps)
    assert np.abs(local.frames - npz.frames).max() < 1e-3  # within 1 mm


def test_a_sequences_parts_wait_on_each_other_and_a_cancel_drops_them_all(settings):
    """Chunks, then the smoothing, then one finish job per chunk, then the assembly (RQ dependencies), on a
    queue no worker serves; cancel_parts drops every part not started, cancel_queued the assembly."""
    from rq.job import Job

    from jobstore.queue import JobQueue
    from jobstore.records import JobRecord
    from jobstore.sequences import (cancel_parts, cancel_queued, enqueue_sequence, finish_job_id, part_job_ids,
                                    smooth_job_id)
    from jobstore.storage import new_job_id, utcnow
    from solver.sequence.solve import chunk_plan
    queue = JobQueue(settings.model_copy(update={"queue_name": f"{settings.queue_name}-parts"}))
    job_id = new_job_id()
    plan = chunk_plan(40, SequenceOptions())
    record = JobRecord(id=job_id, created_at=utcnow(), kind="sequence",
                       sequence={"frames": 40, "fps": 30.0, "chunks": [
                           {"index": c.index, "first": c.first, "start": c.start, "stop": c.stop,
                            "rq_id": f"{job_id}_chunk{c.index}"} for c in plan]})
    assembly = enqueue_sequence(queue, record)
    chunks = [f"{job_id}_chunk{c.index}" for c in plan]
    finishes = [finish_job_id(job_id, c.index) for c in plan]
    assert len(plan) == 3 and part_job_ids(record) == chunks + [smooth_job_id(job_id)] + finishes
    jobs = {j: Job.fetch(j, connection=queue.redis) for j in part_job_ids(record) + [job_id]}
    assert queue.queue.job_ids == chunks  # only the chunks can start
    assert sorted(jobs[smooth_job_id(job_id)].dependency_ids) == sorted(chunks)
    assert all(jobs[f].dependency_ids == [smooth_job_id(job_id)] for f in finishes)
    assert sorted(assembly.dependency_ids) == sorted(finishes)
    assert {jobs[j].get_status() for j in jobs if j not in chunks} == {"deferred"}
    cancel_parts(queue.redis, record)
    assert {jobs[j].get_status() for j in part_job_ids(record)} == {"canceled"} and queue.queue.job_ids == []
    assert assembly.get_status() == "deferred"  # dropped once a failure's reason is recorded: cancel_queued
    cancel_queued(queue.redis, job_id)
    assert assembly.get_status() == "canceled"
