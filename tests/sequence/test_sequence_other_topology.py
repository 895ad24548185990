"""A sequence onto a target of another topology (issue 15): the template fitted to the target once, the sequence
solved on it, every frame carried onto the target's own mesh; the animated GLB keeps the target's UVs, material
and texture. The command line (--source-frames, --source-animated) and a chunked sequence job through the real
service (one fit job the chunks wait for) give the carried frames of the sequence solved here on the fitted
template."""
import io
import json
import time

import numpy as np
import pygltflib
import pytest
import trimesh
from rq.job import Job

import cli
from sequence_helpers import FAST, walk
from service_helpers import REPO, gltf_report, wait_for, wait_status
from solver.registration.target import fit_target, output_frames
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import prepare_template
from solver.io.meshes import mesh_bytes, read_mesh, read_trimesh
from solver.io.sequences import npz_bytes, read_sequence
from solver.options import preset_options
from solver.segmentation import load_segmentation
from solver.sequence.solve import SequenceOptions, retarget_sequence

TARGETS = REPO / "examples" / "targets"
TEXTURED = TARGETS / "shoulder_rub_medium_textured.glb"  # 14,898 vertices, anny's UV map, a 256 px texture
REMESHED = TARGETS / "hands_on_hips_thin_to_big_remeshed.glb"  # 8,234 vertices
SKINNED = REPO / "examples" / "skinned" / "walk_thin_to_big"
FRAMES = 4
# fast: two chunks of two frames (one overlap frame), warm frames of one iteration
SEQ = dict(chunk_frames=2, chunk_overlap=1, chunk_blend=1, warm_max_iterations=1, warm_min_iterations=1,
           quality_every=0)
OPTIONS = dict(FAST, max_iterations=3, min_iterations=3)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The bundled walk's first frames, its source rest and segmentation as files; options files."""
    c = walk()
    out = tmp_path_factory.mktemp("toposeq")
    paths = {"source_rest": out / "rest.ply", "segmentation": out / "seg.json", "source_frames": out / "walk.npz",
             "options": out / "options.json", "sequence_options": out / "seq.json"}
    paths["source_rest"].write_bytes(mesh_bytes(c.source_rest, c.faces, "ply"))
    paths["segmentation"].write_text(json.dumps(c.segmentation))
    paths["source_frames"].write_bytes(npz_bytes(c.frames[:FRAMES], c.faces, 30.0))
    paths["options"].write_text(json.dumps(OPTIONS))
    paths["sequence_options"].write_text(json.dumps(SEQ))
    return paths


@pytest.fixture(scope="module")
def reference(files):
    """The walk's frames (as the files have them) solved here on the template fitted to the textured target and
    carried onto its mesh: (frames (FRAMES, 14898, 3), faces, visual, the fit's report)."""
    V_sr, F = read_mesh(files["source_rest"])
    frames = read_sequence(files["source_frames"]).frames
    seg = load_segmentation(files["segmentation"].read_text(), len(V_sr), F)
    options = preset_options("default", **OPTIONS)
    inputs = TransferInputs(V_sr, frames[0], None, F, seg, read_trimesh(TEXTURED))
    fitted, target_fit = fit_target(inputs, options)
    template = prepare_template(fitted.source_rest, fitted.target_rest, F, seg, options)
    result = retarget_sequence(template, frames, SequenceOptions(**SEQ), fps=30.0)
    return (*output_frames(result.frames, fitted, target_fit), target_fit.report())


def check_textured_glb(path, frames: int, target: trimesh.Trimesh) -> np.ndarray:
    """The frames of an animated GLB on ``target``'s own mesh (its faces, its UVs, a texture), Khronos-valid."""
    report = gltf_report(path)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasMorphTargets"] and info["hasTextures"]
    assert info["totalVertexCount"] == len(target.vertices) and info["totalTriangleCount"] == len(target.faces)
    seq = read_sequence(path)
    assert seq.frames.shape == (frames, len(target.vertices), 3) and (seq.faces == target.faces).all()
    back = read_trimesh(path)  # frame 0 with its visual
    assert np.allclose(back.visual.uv, target.visual.uv, atol=1e-6)
    gltf = pygltflib.GLTF2().load(str(path))
    assert len(gltf.images) == 1 and gltf.materials[0].pbrMetallicRoughness.baseColorTexture is not None
    return seq.frames


def test_run_source_frames_onto_a_textured_target_of_its_own_mesh(files, reference, tmp_path, capsys):
    expected, faces, _, fit = reference
    out, report = tmp_path / "walk.glb", tmp_path / "report.json"
    args = [f"--{k.replace('_', '-')}={v}" for k, v in files.items()]
    assert cli.main(["run", *args, f"--target-rest={TEXTURED}", f"--out={out}", f"--report={report}",
                     "--quiet"]) == 0
    assert "split along its UV seams" in capsys.readouterr().out  # anny's own mesh, textured: solved, not fitted
    target = read_trimesh(TEXTURED)
    assert (faces == target.faces).all()
    frames = check_textured_glb(out, FRAMES, target)
    assert np.abs(frames - expected).max() < 1e-5  # float32 in the file
    # the frames move the target: not frame 0 repeated, nor the fitted template's vertices
    assert np.abs(frames[-1] - frames[0]).max() > 0.01
    written = json.loads(report.read_text())["target_fit"]
    assert written["target_vertices"] == 14898 and written["fraction_beyond_threshold"] == 0.0
    assert written["mean"] == pytest.approx(fit["mean"])


def test_run_source_animated_onto_a_remeshed_target(tmp_path, files, capsys):
    out = tmp_path / "walk.usdc"
    assert cli.main(["run", f"--source-animated={SKINNED / 'character.glb'}", f"--target-rest={REMESHED}",
                     f"--joint-parts={SKINNED / 'joint_parts.json'}", "--fps=2.5", f"--out={out}",
                     f"--options={files['options']}", f"--sequence-options={files['sequence_options']}",
                     "--quiet"]) == 0
    assert "target fitted in" in capsys.readouterr().out
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.Open(str(out))
    points = UsdGeom.Mesh.Get(stage, "/Result/Mesh").GetPointsAttr()
    V, F = read_mesh(REMESHED)
    assert len(points.GetTimeSamples()) == 3  # 1.17 s of animation at 2.5 fps
    frames = np.array([np.asarray(points.Get(t)) for t in points.GetTimeSamples()])
    assert frames.shape == (3, 8234, 3)
    assert np.abs(frames[0] - V).max() > 0.01 and np.abs(frames[2] - frames[0]).max() > 0.01


def submit_sequence(client, files: dict, target: tuple[str, bytes]) -> str:
    """The id of a chunked sequence job (OPTIONS, SEQ) of the walk's files onto ``target`` (name, bytes)."""
    upload = {k: (p.name, p.read_bytes()) for k, p in files.items() if k in ("source_rest", "segmentation",
                                                                              "source_frames")}
    upload["target_rest"] = target
    r = client.post("/v1/jobs", files=upload, data={"options": json.dumps(OPTIONS), "sequence": json.dumps(SEQ)})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def test_a_chunked_sequence_job_fits_once_and_carries_every_frame(client, one_worker, files, reference, settings,
                                                                   tmp_path):
    expected, _, _, fit = reference
    job_id = submit_sequence(client, files, (TEXTURED.name, TEXTURED.read_bytes()))
    status = wait_status(client, job_id, ("finished", "failed"), timeout=240)
    assert status["status"] == "finished", status.get("error")
    # one fit, stored with the job's inputs; both chunks waited for it
    from jobstore.queue import JobQueue
    redis = JobQueue(settings).redis
    record = json.loads((settings.storage_dir / "jobs" / job_id / "job.json").read_text())
    fit_id = record["sequence"]["fit"]["rq_id"]
    assert len(record["sequence"]["chunks"]) == 2
    for chunk in record["sequence"]["chunks"]:
        assert Job.fetch(chunk["rq_id"], connection=redis).dependency_ids == [fit_id]
    assert (settings.storage_dir / "jobs" / job_id / "inputs" / "target_fit.npz").is_file()
    assert status["quality"]["target_fit"]["mean"] == pytest.approx(fit["mean"])

    glb = tmp_path / "result.glb"
    glb.write_bytes(client.get(status["links"]["result_glb"]).content)
    frames = check_textured_glb(glb, FRAMES, read_trimesh(TEXTURED))
    assert np.abs(frames - expected).max() < 1e-5
    npz = np.load(io.BytesIO(client.get(status["links"]["result_npz"]).content))
    assert np.abs(npz["frames"] - expected).max() < 1e-5 and npz["uv"].shape == (14898, 2)


def test_a_target_the_template_cannot_fit_fails_the_sequence_job_before_any_chunk(client, one_worker, files,
                                                                                   settings):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    sphere.apply_translation([0.0, 0.5, 0.0])
    job_id = submit_sequence(client, files, ("sphere.ply", sphere.export(file_type="ply")))
    status = wait_status(client, job_id, ("finished", "failed"), timeout=120)
    assert status["status"] == "failed" and "the source's template does not fit this target" in status["error"]
    from jobstore.queue import JobQueue
    redis = JobQueue(settings).redis
    record = json.loads((settings.storage_dir / "jobs" / job_id / "job.json").read_text())
    for chunk in record["sequence"]["chunks"]:  # never run: cancelled with the job
        assert Job.fetch(chunk["rq_id"], connection=redis).get_status() == "canceled"


def test_a_sequence_cancelled_while_its_target_is_fitted_stops_the_fit(client, one_worker, files, settings):
    """The fit job checks the cancel flag between its ICP steps: cancelled while it runs, it ends within about
    the progress interval and stores no fit."""
    job_id = submit_sequence(client, files, (REMESHED.name, REMESHED.read_bytes()))
    from jobstore.queue import JobQueue
    redis = JobQueue(settings).redis
    record = json.loads((settings.storage_dir / "jobs" / job_id / "job.json").read_text())
    fit = Job.fetch(record["sequence"]["fit"]["rq_id"], connection=redis)
    wait_for(lambda: fit.get_status() == "started", 120, 0.05, what="the fit job to start")
    time.sleep(0.3)  # into its ICP steps
    start = time.monotonic()
    assert client.delete(f"/v1/jobs/{job_id}").status_code in (200, 202)
    wait_for(lambda: fit.get_status() in ("finished", "failed"), 30, 0.05, what="the fit job to end")
    stopped_after = time.monotonic() - start
    assert fit.return_value() == {"status": "cancelled"}
    assert stopped_after < 1.5, f"the fit went on {stopped_after:.1f} s after the cancel"
    assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "cancelled"
    assert not (settings.storage_dir / "jobs" / job_id / "inputs" / "target_fit.npz").exists()
