"""``shape-transfer submit --source-frames`` and ``submit --example <sequence>`` against the live service
(real API, real worker, real Redis), and the sequence flags that ``run`` and ``submit`` share."""
import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
import threading

import numpy as np
import pygltflib
import pytest

import cli
from cli.sequences import sequence_options
from sequence_helpers import FAST, WALK, walk
from service_helpers import EXAMPLE, REPO, wait_for, wait_status
from solver.io.meshes import mesh_bytes
from solver.io.sequences import npz_bytes, read_sequence
from service_helpers import cli as run_cli

SEQUENCE_EXAMPLE = "walk_thin_to_big"
# fast: these tests check the command line and the service's plumbing, not the solver
SEQ_FILE = dict(chunk_overlap=1, chunk_blend=1, warm_max_iterations=1, warm_min_iterations=1, quality_every=0)
FRAMES = 4


@pytest.fixture(scope="module")
def sequence_files(tmp_path_factory):
    """The bundled walk's first frames as upload files, and a --sequence-options file."""
    c = walk()
    out = tmp_path_factory.mktemp("sequence")
    files = {"source_rest": out / "rest.ply", "target_rest": out / "target.ply",
             "segmentation": out / "seg.json", "source_frames": out / "walk.npz"}
    files["source_rest"].write_bytes(mesh_bytes(c.source_rest, c.faces, "ply"))
    files["target_rest"].write_bytes(mesh_bytes(c.target_rest, c.faces, "ply"))
    files["segmentation"].write_text(json.dumps(c.segmentation))
    files["source_frames"].write_bytes(npz_bytes(c.frames[:FRAMES], c.faces, 30.0))
    (out / "seq.json").write_text(json.dumps(SEQ_FILE))
    return files


def file_args(files: dict) -> list[str]:
    return [arg for field, path in files.items() for arg in (f"--{field.replace('_', '-')}", str(path))]


def cli_on_a_tty(args, env, cwd) -> tuple[int, str, str]:
    """Run the command line with stderr on a pseudo-terminal (so it draws its progress bar):
    (exit status, stdout, everything written to the terminal)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))
    proc = subprocess.Popen([sys.executable, "-c", "import sys, cli; sys.exit(cli.main())", *args], env=env,
                            cwd=cwd, stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    written = []

    def drain():
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                return
            if not data:
                return
            written.append(data)
    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        out, _ = proc.communicate(timeout=120)
    finally:
        reader.join(5)
        os.close(master)
    return proc.returncode, out, b"".join(written).decode(errors="replace")


def test_run_and_submit_build_the_same_sequence_options(tmp_path):
    (tmp_path / "seq.json").write_text(json.dumps({"chunk_overlap": 2, "cutoff_hz": 9.0}))
    flags = ["--fps", "24", "--cutoff", "3", "--no-filter", "--chunk-frames", "4", "--warm-iters", "5",
             "--sequence-options", str(tmp_path / "seq.json")]
    parser = cli.build_parser()
    local = sequence_options(parser.parse_args(["run", "--source-frames", "w.npz", "--out", "o.glb", *flags]))
    remote = sequence_options(parser.parse_args(["submit", "--source-frames", "w.npz", *flags]))
    assert local == remote
    # the flags win over the file; only what was given is set (what submit sends as `sequence`)
    assert remote.model_dump(exclude_unset=True) == {"fps": 24.0, "cutoff_hz": 3.0, "filter": False,
                                                     "chunk_frames": 4, "warm_max_iterations": 5,
                                                     "chunk_overlap": 2}


@pytest.mark.parametrize("args, expected", [
    (["submit", "--source-frames", "{walk}", "--source-pose", "{rest}", "--source-rest", "{rest}",
      "--target-rest", "{rest}", "--segmentation", "{seg}"], "--source-frames (a sequence) or --source-pose"),
    (["submit", "--source-frames", "{dir}/missing.npz", "--source-rest", "{rest}", "--target-rest", "{rest}",
      "--segmentation", "{seg}"], "missing.npz: no such file"),
    (["submit", "--source-frames", "{walk}", "--source-rest", "{rest}", "--segmentation", "{seg}"],
     "missing --target-rest"),
    (["submit", "--source-frames", "{seg}", "--source-rest", "{rest}", "--target-rest", "{rest}",
      "--segmentation", "{seg}"], "seg.json: unsupported sequence format '.json'"),
    (["submit", "--source-frames", "{walk}", "--example", SEQUENCE_EXAMPLE],
     "give --example or the files (--source-frames), not both"),
    (["submit", "--example", SEQUENCE_EXAMPLE, "--cutoff", "-1"], "--cutoff: Input should be greater than 0"),
    (["submit", "--example", SEQUENCE_EXAMPLE, "--sequence-options", "{bad}"], "bad.json: chunk_overlap: "),
    (["submit", "--example", SEQUENCE_EXAMPLE, "--sequence-options", "{dir}/none.json"], "none.json: not a JSON"),
    (["submit", "--source-pose", "{rest}", "--fps", "24"],
     "--fps: only with --source-frames, --source-animated (or a sequence --example)"),
    (["submit", "--source-animated", "{rest}", "--source-rest", "{rest}", "--target-rest", "{rest}"],
     "give --source-animated or --source-rest, not both"),
    (["run", "--source-frames", "{walk}", "--source-rest", "{rest}", "--target-rest", "{rest}",
      "--segmentation", "{seg}", "--joint-parts", "{seg}", "--out", "{dir}/o.glb"],
     "--joint-parts: only with --source-animated"),
    (["run", "--source-animated", "{rest}", "--target-rest", "{rest}", "--out", "{dir}/o.glb"],
     "rest.ply: an animated source must be a skinned .glb or .gltf"),
    (["run", "--source-frames", "{walk}", "--source-rest", "{rest}", "--target-rest", "{rest}",
      "--segmentation", "{seg}", "--out", "{dir}/o.glb", "--chunk-frames", "-1"], "--chunk-frames: Input should"),
    (["run", "--case", "examples/" + EXAMPLE, "--out", "{dir}/o.ply", "--no-filter"],
     "--no-filter: only with --source-frames"),
])
def test_bad_sequence_input_is_one_line_naming_it(args, expected, sequence_files, tmp_path, capsys):
    (tmp_path / "bad.json").write_text(json.dumps({"chunk_overlap": -1}))
    values = {"walk": sequence_files["source_frames"], "rest": sequence_files["source_rest"],
              "seg": sequence_files["segmentation"], "dir": tmp_path, "bad": tmp_path / "bad.json"}
    assert cli.main([a.format(**values) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("shape-transfer: error: ") and expected in err, err


def test_submit_source_frames_wait_downloads_the_animated_glb(api_url, one_worker, service_env, settings,
                                                              sequence_files, tmp_path):
    env = {**service_env, "PYTHONPATH": str(REPO), "SHAPE_TRANSFER_URL": api_url}
    out = tmp_path / "walk.glb"
    rc, stdout, terminal = cli_on_a_tty(
        ["submit", *file_args(sequence_files), "--fps", "24", "--cutoff", "3", "--chunk-frames", "2",
         "--sequence-options", str(sequence_files["source_frames"].parent / "seq.json"),
         "--max-iters", str(FAST["max_iterations"]), "--options", json.dumps(FAST), "--wait", "--out", str(out)],
        env, tmp_path)
    assert rc == 0, terminal
    assert f"{out}: job " in stdout and f"finished, {FRAMES} frames at 24 fps" in stdout, stdout
    job_id = stdout.split("job ")[1].split()[0]
    # the bar counts the clip's own frames (2 chunks of 2; the second's 1 overlap frame, solved again, is not one)
    assert re.search(rf" [1-{FRAMES}]/{FRAMES} \[[^]]*frame", terminal), terminal

    # the flags reached the job
    record = json.loads((settings.storage_dir / "jobs" / job_id / "job.json").read_text())
    assert record["kind"] == "sequence" and record["sequence"]["fps"] == 24.0
    assert {k: record["sequence"]["options"][k] for k in ("cutoff_hz", "chunk_frames", "filter", "chunk_overlap")} \
        == {"cutoff_hz": 3.0, "chunk_frames": 2, "filter": True, "chunk_overlap": 1}
    assert [c["first"] for c in record["sequence"]["chunks"]] == [0, 1]

    # an animated GLB: frame 0 the base, one morph target a frame, one weights animation keyed at k/fps
    gltf = pygltflib.GLTF2().load(str(out))
    assert len(gltf.meshes) == 1 and len(gltf.meshes[0].primitives[0].targets) == FRAMES - 1
    assert len(gltf.animations) == 1 and gltf.animations[0].channels[0].target.path == "weights"
    times = gltf.accessors[gltf.animations[0].samplers[0].input]
    assert times.count == FRAMES and times.max[0] == pytest.approx((FRAMES - 1) / 24)
    result = read_sequence(out)
    source = walk().frames[:FRAMES]
    assert result.frames.shape == source.shape and result.fps == pytest.approx(24.0)
    assert np.abs(result.frames - source).max() > 0.01  # the target's shape, not the source's frames


def test_submit_sequence_example_resolves_it_on_the_server(api_url, client, one_worker, service_env, tmp_path):
    listed = client.get("/v1/examples", params={"kind": "sequence"}).json()["examples"]
    walk_info = next(e for e in listed if e["name"] == SEQUENCE_EXAMPLE)
    assert walk_info["kind"] == "sequence" and walk_info["frames"] == 36 and walk_info["fps"] == 30.0
    assert SEQUENCE_EXAMPLE not in {e["name"] for e in client.get("/v1/examples").json()["examples"]}

    env = {**service_env, "PYTHONPATH": str(REPO), "SHAPE_TRANSFER_URL": api_url}
    (tmp_path / "seq.json").write_text(json.dumps({**SEQ_FILE, "chunk_overlap": 0, "chunk_blend": 0}))
    r = run_cli(["submit", "--example", SEQUENCE_EXAMPLE, "--chunk-frames", "2", "--sequence-options",
                 str(tmp_path / "seq.json"), "--options", json.dumps(FAST)], env, tmp_path)
    assert r.returncode == 0, r.stderr
    job_id = r.stdout.strip()
    status = client.get(f"/v1/jobs/{job_id}").json()
    assert status["kind"] == "sequence" and status["example"] == SEQUENCE_EXAMPLE and status["frames"] == 36
    assert status["options"]["up"] == "y" and status["progress"]["frames"] == 36  # the example's case.json
    # a worker read the example's frames from the server's examples folder and solved one
    wait_for(lambda: (client.get(f"/v1/jobs/{job_id}").json()["progress"] or {}).get("frames_done", 0) >= 1, 60,
             interval=0.2, what="the example's first frame")
    assert client.get(f"/v1/jobs/{job_id}/inputs/target_rest.glb").status_code == 200
    assert client.get(f"/v1/jobs/{job_id}/inputs/source_pose.glb").status_code == 404
    assert client.delete(f"/v1/jobs/{job_id}").status_code in (200, 202)
    wait_status(client, job_id, ("cancelled",), timeout=30)

    # a case is not a sequence: the service refuses the sequence flags, naming the field
    r = run_cli(["submit", "--example", EXAMPLE, "--fps", "24"], env, tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("shape-transfer: error: sequence: "), r.stderr
    r = run_cli(["submit", "--example", "no_such_example"], env, tmp_path)
    assert r.returncode == 2 and "example: no bundled example named 'no_such_example'" in r.stderr, r.stderr


def test_run_case_of_a_bundled_sequence_solves_the_whole_sequence(tmp_path, capsys):
    """``run --case examples/sequences/<name>`` takes the sequence's frames, bodies, segmentation and up axis."""
    out, report, options = tmp_path / "walk.npz", tmp_path / "report.json", tmp_path / "options.json"
    options.write_text(json.dumps({"min_iterations": 2}))
    rc = cli.main(["run", "--case", str(WALK), "--out", str(out), "--report", str(report), "--quiet",
                   "--chunk-frames", "0", "--warm-iters", "1", "--max-iters", "2", "--options", str(options)])
    assert rc == 0, capsys.readouterr().err
    result, source = read_sequence(out), walk().frames
    assert result.frames.shape == source.shape and result.fps == pytest.approx(walk().fps)
    assert np.abs(result.frames - source).max() > 0.01  # the target's shape, not the source's frames
    rep = json.loads(report.read_text())
    assert rep["frames"] == len(source) and rep["options"]["up"] == walk().info.get("up", "y")
    assert rep["iterations_per_frame"]["warm_mean"] == 1 and rep["temporal"]["foot_sliding_mm"]["max"] < 5
    assert cli.main(["run", "--case", str(WALK), "--source-frames", str(out), "--out", str(out)]) == 2
    assert "give --case or the files (--source-frames), not both" \
        in capsys.readouterr().err
