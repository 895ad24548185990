"""What the studio's viewer reads: input meshes as GLB, result highlights, iteration snapshots."""
import json

import numpy as np
import trimesh

from service_helpers import REPO, wait_status

EXAMPLE = "hands_on_hips_thin_to_big"


def glb_vertices(data: bytes) -> np.ndarray:
    scene = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", process=False)
    mesh = scene if isinstance(scene, trimesh.Trimesh) else next(iter(scene.geometry.values()))
    return np.asarray(mesh.vertices)


def test_inputs_highlights_and_snapshots_of_a_finished_job(client, one_worker):
    from solver.io.cases import load_case
    case = load_case(REPO / "examples" / EXAMPLE)
    # the one worker busy with a long job ahead (cancelled below): this one is read while surely queued
    r = client.post("/v1/jobs", data={"example": "step_contact_free",
                                      "options": json.dumps({"max_iterations": 5000, "min_iterations": 5000})})
    assert r.status_code == 202, r.text
    ahead = r.json()["id"]
    options = {"max_iterations": 4, "min_iterations": 4, "snapshot_iterations": [0, 2, 4, 99]}
    r = client.post("/v1/jobs", data={"example": EXAMPLE, "options": json.dumps(options)})
    assert r.status_code == 202, r.text
    job = r.json()
    links = job["links"]
    assert links["inputs"]["source_pose"] == f"/v1/jobs/{job['id']}/inputs/source_pose.glb"

    # inputs exist from the start, vertex order kept
    r = client.get(links["inputs"]["source_pose"])
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    np.testing.assert_allclose(glb_vertices(r.content), case.meshes["source_pose"], atol=1e-6)
    assert client.get(f"/v1/jobs/{job['id']}/inputs/source_pose.glb").content == r.content  # cached, same bytes
    assert client.get(f"/v1/jobs/{job['id']}/inputs/result.glb").status_code == 422
    # a bundled case's naive transfer, for a viewer to lay over the result
    naive = client.get(links["inputs"]["target_pose_naive"])
    np.testing.assert_allclose(glb_vertices(naive.content), case.meshes["target_pose_naive"], atol=1e-6)
    wait_status(client, ahead, {"running"}, 60)
    assert client.get(links["self"]).json()["status"] == "queued"
    r = client.get(links["highlights"])
    assert r.status_code == 409 and r.json()["detail"]["reason"].startswith("job is queued"), r.text
    assert client.delete(f"/v1/jobs/{ahead}").status_code == 202  # (running: asked to stop)

    wait_status(client, job["id"], {"finished"}, 60)
    assert client.get(f"/v1/jobs/{ahead}").json()["status"] == "cancelled"
    # the ground the solver used ('auto': the source pose's lowest point), for the viewer's grid
    from solver.units import ground_height, up_vector
    status = client.get(links["self"]).json()
    assert status["ground"] == ground_height(case.meshes["source_pose"], up_vector("y"), "auto")
    h = client.get(links["highlights"]).json()
    n = len(case.meshes["source_rest"])
    assert h["vertex_count"] == n
    for key in ("penetrating", "below_ground", "contacts_kept", "contacts_lost"):
        assert all(0 <= i < n for i in h[key]) and h[key] == sorted(set(h[key])), key
    assert not set(h["contacts_kept"]) & set(h["contacts_lost"])
    quality = client.get(links["self"]).json()["quality"]
    assert len(h["contacts_kept"]) + len(h["contacts_lost"]) > 0  # hands on hips, feet on the ground
    assert len(h["below_ground"]) == (quality["penetration"]["below_ground"] or {}).get("vertices", 0)

    snaps = client.get(links["snapshots"]).json()
    assert snaps["iterations"] == [0, 2, 4]  # 99 was never reached
    r = client.get(snaps["links"]["0"])
    assert r.status_code == 200
    assert glb_vertices(r.content).shape == (n, 3)
    assert client.get(f"/v1/jobs/{job['id']}/snapshots/3.glb").json()["detail"]["code"] == "not_found"


def test_highlights_list_what_the_quality_report_counts():
    from solver.io.cases import case_inputs, load_case
    from solver.evaluation.highlights import highlights
    from solver.evaluation.metrics import measure, metric_setup
    from solver.options import preset_options
    case = load_case(REPO / "examples" / EXAMPLE)
    setup = metric_setup(case_inputs(case), preset_options("default"))
    V = case.meshes["target_pose_naive"]  # the naive transfer: hands sink into the hips
    h, q = highlights(V, setup), measure(V, setup)
    pen = q["penetration"]
    # a vertex inside both kinds of part is counted once in the list, once per kind in the report
    assert max(pen["non_adjacent"]["vertices"], pen["adjacent_off_seam"]["vertices"]) <= len(h["penetrating"]) \
        <= pen["non_adjacent"]["vertices"] + pen["adjacent_off_seam"]["vertices"]
    assert len(h["penetrating"]) > 0
    assert len(h["below_ground"]) == (pen["below_ground"] or {}).get("vertices", 0)
    assert len(h["contacts_kept"]) >= q["contacts"]["ground_kept"] > 0


def test_a_sequence_jobs_source_frames_as_an_animated_glb(client):
    """A sequence job's inputs for the viewer: its source frames as an animated GLB (its result's layout), no
    source_pose, the ground from the submit; read while it is queued (no worker: it is cancelled after)."""
    from solver.io.sequences import load_sequence_case, read_sequence
    from solver.sequence.solve import sequence_ground
    from solver.options import preset_options
    from jobstore.inputs import example_defaults
    name = "walk_thin_to_big"
    case = load_sequence_case(REPO / "examples" / "sequences" / name)
    job = client.post("/v1/jobs", data={"example": name}).json()
    try:
        links = job["links"]
        assert set(links["inputs"]) == {"source_rest", "source_frames", "target_rest"}
        r = client.get(links["inputs"]["source_frames"])
        assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
        frames = read_sequence(r.content, "source_frames.glb")
        assert frames.frames.shape == case.frames.shape and frames.fps == job["fps"]
        np.testing.assert_allclose(frames.frames, case.frames, atol=1e-5)
        missing = client.get(f"/v1/jobs/{job['id']}/inputs/source_pose.glb")
        assert missing.status_code == 404 and missing.json()["detail"]["field"] == "source_pose"
        defaults = example_defaults(REPO / "examples", name)
        assert job["ground"] == sequence_ground(case.frames, preset_options("default", **defaults))
    finally:
        client.delete(f"/v1/jobs/{job['id']}")
    pose = client.post("/v1/jobs", data={"example": EXAMPLE}).json()
    client.delete(f"/v1/jobs/{pose['id']}")
    assert client.get(f"/v1/jobs/{pose['id']}/inputs/source_frames.glb").status_code == 404


def test_example_previews(client):
    examples = {e["name"]: e for e in client.get("/v1/examples").json()["examples"]}
    link = examples[EXAMPLE]["preview"]
    assert link == f"/v1/examples/{EXAMPLE}/preview.png"
    r = client.get(link)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content == (REPO / "examples" / EXAMPLE / "preview.png").read_bytes()
    sequences = client.get("/v1/examples?kind=sequence").json()["examples"]
    assert sequences and all(e["preview"] is None for e in sequences)  # none drawn for the animations
    assert client.get(f"/v1/examples/{sequences[0]['name']}/preview.png").status_code == 404
    assert client.get("/v1/examples/no_such_case/preview.png").json()["detail"]["field"] == "name"
