"""The script client: ``shape-transfer submit --wait``, ``status`` and ``download`` against the live service."""
import json

from service_helpers import EXAMPLE, REPO, cli
from solver.io.meshes import read_mesh



def test_submit_wait_status_download(api_url, one_worker, service_env, case_files, tmp_path):
    env = {**service_env, "PYTHONPATH": str(REPO), "SHAPE_TRANSFER_URL": api_url}
    files = [arg for field, path in case_files.items() for arg in (f"--{field.replace('_', '-')}", str(path))]
    out = tmp_path / "result.glb"
    r = cli(["submit", *files, "--max-iters", "4", "--wait", "--out", str(out)], env, tmp_path)
    assert r.returncode == 0, r.stderr
    assert out.exists() and "finished" in r.stdout
    job_id = r.stdout.split("job ")[1].split()[0]
    V, F = read_mesh(out)
    assert len(V) == len(read_mesh(case_files["source_pose"])[0])

    r = cli(["status", job_id], env, tmp_path)
    assert r.returncode == 0 and json.loads(r.stdout)["status"] == "finished"
    r = cli(["download", job_id, "--format", "ply"], env, tmp_path)
    assert r.returncode == 0 and (tmp_path / f"{job_id}.ply").exists()

    r = cli(["submit", "--example", EXAMPLE, "--options", '{"max_iterations": 0}'], env, tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("shape-transfer: error: options.max_iterations: "), r.stderr
    assert r.stderr.count("\n") == 1
    r = cli(["status", job_id, "--url", "http://127.0.0.1:9"], env, tmp_path)
    assert r.returncode == 1 and "cannot reach the service" in r.stderr
