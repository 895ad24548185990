"""A target of another topology over HTTP: the upload is accepted, the job's result is on the target's own
mesh with the fit error in its report; a target the template cannot fit fails the job with that error."""
import json
import time

import trimesh

from service_helpers import EXAMPLE, REPO, upload, wait_for, wait_status
from solver.io.meshes import read_mesh

REMESHED = REPO / "examples" / "targets" / f"{EXAMPLE}_remeshed.glb"


def _submit(client, case_files, target: tuple[str, bytes], **options) -> dict:
    r = client.post("/v1/jobs", files=upload(case_files, {"target_rest": target}),
                    data={"options": json.dumps(options)})
    assert r.status_code == 202, r.text
    return r.json()


def test_a_remeshed_target_is_solved_onto_its_own_mesh(client, one_worker, case_files):
    job = _submit(client, case_files, ("remeshed.glb", REMESHED.read_bytes()), max_iterations=3, min_iterations=3)
    status = wait_status(client, job["id"], ("finished", "failed"), timeout=240)
    assert status["status"] == "finished", status.get("error")
    V, F = read_mesh(client.get(status["links"]["result_glb"]).content, "result.glb")
    V_in, F_in = read_mesh(REMESHED)
    assert len(V) == len(V_in) == 8234 and (F == F_in).all()
    fit = status["quality"]["target_fit"]
    assert fit["target_vertices"] == 8234 and fit["fraction_beyond_threshold"] == 0.0 and fit["mean"] < 2e-3
    flags = client.get(status["links"]["highlights"]).json()
    assert flags["vertex_count"] == 8234


def test_source_pose_must_still_match_source_rest(client, case_files):
    r = client.post("/v1/jobs", files=upload(case_files, {"source_pose": ("pose.glb", REMESHED.read_bytes())}))
    assert r.status_code == 422
    d = r.json()["detail"]
    assert d["field"] == "source_pose" and d["reason"].startswith("8234 vertices, source_rest has 13718")


def test_a_sphere_target_fails_the_job_with_the_fit_error(client, one_worker, case_files):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    sphere.apply_translation([0.0, 0.5, 0.0])
    job = _submit(client, case_files, ("sphere.ply", sphere.export(file_type="ply")))
    status = wait_status(client, job["id"], ("finished", "failed"), timeout=240)
    assert status["status"] == "failed"
    assert "the source's template does not fit this target" in status["error"] and "mean" in status["error"]


def test_a_job_cancelled_while_its_target_is_fitted_stops_within_a_second(client, one_worker, case_files):
    """The fit of the template (3-8 s) checks the cancel flag between its ICP steps: a cancel during it ends the
    job in about the progress interval, not after the whole fit and the solve's first iteration."""
    job = _submit(client, case_files, ("remeshed.glb", REMESHED.read_bytes()), max_iterations=3)
    fitting = lambda: (lambda b: b["progress"] and b["progress"]["phase"] == "fitting")(  # noqa: E731
        client.get(f"/v1/jobs/{job['id']}").json())
    wait_for(fitting, 120, 0.05, what="the fit to start")
    start = time.monotonic()
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 202
    done = wait_status(client, job["id"], ("cancelled", "finished", "failed"), timeout=30)
    stopped_after = time.monotonic() - start
    assert done["status"] == "cancelled", done
    assert stopped_after < 1.5, f"the fit went on {stopped_after:.1f} s after the cancel"
