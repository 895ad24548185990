"""`shape-transfer run` end to end: files in, result and report out; bad input exits 2 with one line."""
import json

import numpy as np

from solver.io.meshes import read_mesh, write_mesh
from solver_cases import EXAMPLES, case, run

CASE = "hands_on_hips_thin_to_big"



def _write_inputs(tmp_path, **replace):
    c = case(CASE)
    paths = {}
    for key in ("source_rest", "source_pose", "target_rest"):
        paths[key] = tmp_path / f"{key}.obj"
        write_mesh(paths[key], replace.get(key, c.meshes[key]), c.faces)
    paths["segmentation"] = tmp_path / "seg.json"
    paths["segmentation"].write_text(json.dumps(c.segmentation))
    return paths


def test_run_writes_result_and_report(tmp_path):
    p = _write_inputs(tmp_path)
    out, report = tmp_path / "result.glb", tmp_path / "report.json"
    done = run("run", "--source-rest", p["source_rest"], "--source-pose", p["source_pose"],
               "--target-rest", p["target_rest"], "--segmentation", p["segmentation"],
               "--out", out, "--report", report, "--max-iters", 5)
    assert done.returncode == 0, done.stderr
    V, F = read_mesh(out)
    assert np.array_equal(F, case(CASE).faces) and V.shape == case(CASE).meshes["source_pose"].shape
    rep = json.loads(report.read_text())
    assert rep["iterations"] == 5 and rep["options"]["max_iterations"] == 5
    assert set(rep["energy"]) == {"shape", "volume", "repulsion", "attraction", "total"}
    assert all(len(v) == 6 for v in rep["energy"].values())  # the start and every iteration
    assert {"pairs", "ground"} <= set(rep["contacts"]) and rep["seconds"] > 0 and "converged" in rep


def test_run_from_a_bundled_case(tmp_path):
    out = tmp_path / "result.ply"
    done = run("run", "--case", EXAMPLES / CASE, "--out", out, "--max-iters", 3, "--preset", "paper")
    assert done.returncode == 0, done.stderr
    assert read_mesh(out)[0].shape == case(CASE).meshes["source_pose"].shape


def test_invalid_input_exits_2_with_one_line(tmp_path):
    bad = case(CASE).meshes["source_pose"].copy()
    bad[11] = np.nan
    p = _write_inputs(tmp_path, source_pose=bad)
    done = run("run", "--source-rest", p["source_rest"], "--source-pose", p["source_pose"],
               "--target-rest", p["target_rest"], "--segmentation", p["segmentation"], "--out", tmp_path / "r.ply")
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0
    assert "source_pose.obj: vertex 11 has a non-finite coordinate" in done.stderr
    assert not (tmp_path / "r.ply").exists()


def test_bad_option_exits_2(tmp_path):
    done = run("run", "--case", EXAMPLES / CASE, "--out", tmp_path / "r.ply", "--ground", "lava")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "ground" in done.stderr
