"""A skinned, animated glTF as the source (solver/io/skinning.py) and USD out (solver/io/usd.py): the bundled
skinned anny (examples/skinned/walk_thin_to_big, tools/make_skinned.py) against anny's own posed meshes, the
segmentation from its weights against the bundled one, the refusals, the command line and the service."""
import json
from dataclasses import replace

import numpy as np
import pygltflib
import pytest

import cli
from sequence_helpers import FAST
from service_helpers import REPO, gltf_report
from service_helpers import cli as run_cli
from solver.errors import InputError
from solver.io.meshes import read_mesh
from solver.io.sequences import sequence_bytes
from solver.io.skin_segmentation import weight_segmentation
from solver.io.skinning import animated_source, read_animated_source
from solver.io.usd import usd_bytes
from solver.segmentation import load_segmentation

SKINNED = REPO / "examples" / "skinned" / "walk_thin_to_big"
CHARACTER = SKINNED / "character.glb"


@pytest.fixture(scope="module")
def animated():
    return read_animated_source(CHARACTER.read_bytes(), CHARACTER.name)[:2]


def labels_by_name(seg: dict) -> np.ndarray:
    return np.array(seg["parts"])[np.asarray(seg["labels"])]


def test_skinned_frames_equal_annys_own_posed_meshes(animated):
    skinned, seq = animated
    reference = np.load(SKINNED / "reference.npz")
    height = np.ptp(skinned.rest[:, 1])
    assert seq.frames.shape == (36, 13718, 3) and seq.fps == 30.0
    error = np.abs(seq.frames[reference["frames"]] - reference["vertices"]).max()
    assert error < 1e-5 * height, error
    # the bind pose is the rest: the first keyframe has moved the body (walk phase 0, root motion)
    assert np.abs(seq.frames[0] - skinned.rest).max() > 0.05


def test_animation_sampled_at_a_given_fps(animated):
    _, keyframes = animated
    skinned, at15, _ = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name, fps=15.0)
    assert at15.fps == 15.0 and len(at15.frames) == 18  # 35/30 s at 15 fps: t = 0, 1/15, ..., 17/15
    # every other keyframe (up to the float32 keyframe times: 0.1 µm)
    assert np.abs(at15.frames - keyframes.frames[::2]).max() < 1e-6
    between = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name, fps=60.0)[1].frames[1]
    lo, hi = keyframes.frames[0], keyframes.frames[1]  # halfway between two keyframes: between them
    assert np.abs(between - (lo + hi) / 2).max() < 0.2 * np.abs(hi - lo).max()


def test_segmentation_from_skin_weights_matches_the_bundled_one(animated):
    skinned, _ = animated
    bundled = json.loads((SKINNED / "segmentation.json").read_text())
    mapped = weight_segmentation(skinned, json.loads((SKINNED / "joint_parts.json").read_text()))
    assert (labels_by_name(mapped) == labels_by_name(bundled)).mean() >= 0.95
    assert mapped["parents"] == bundled["parents"] and mapped["root"] == bundled["root"]
    # with no map, anny's joint names are recognised: the bundled parts, with no hand-written map
    named = weight_segmentation(skinned)
    assert (labels_by_name(named) == labels_by_name(mapped)).all() and named["parents"] == mapped["parents"]


def test_an_unknown_skeleton_is_grouped_by_its_hierarchy(animated):
    skinned, _ = animated
    renamed = replace(skinned, joint_names=[f"bone{k:03d}" for k in range(len(skinned.joint_names))])
    default = weight_segmentation(renamed)
    load_segmentation(default, len(skinned.rest), skinned.faces)  # a tree of touching parts
    bundled = json.loads((SKINNED / "segmentation.json").read_text())
    ours, theirs = np.asarray(default["labels"]), labels_by_name(bundled)
    inside = sum(np.unique(theirs[ours == p], return_counts=True)[1].max() for p in np.unique(ours))
    assert inside / len(ours) >= 0.99, inside / len(ours)  # each of its parts lies in one of the bundled ones
    assert 17 <= len(default["parts"]) <= 30 and default["root"] == "bone000"


def test_the_skinned_example_passes_the_gltf_validator():
    report = gltf_report(CHARACTER)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["info"]["animationCount"] == 1 and report["info"]["hasSkins"]


def edited(change) -> bytes:
    gltf = pygltflib.GLTF2.load_from_bytes(CHARACTER.read_bytes())
    change(gltf)
    return b"".join(gltf.save_to_bytes())


def strip_weights(g):
    for k in range(3):
        setattr(g.meshes[0].primitives[0].attributes, f"JOINTS_{k}", None)
        setattr(g.meshes[0].primitives[0].attributes, f"WEIGHTS_{k}", None)


def empty_animation(g):
    g.animations[0].channels = []


def joint_outside(g):
    g.skins[0].joints[5] = len(g.nodes) + 3


def second_root(g):
    g.nodes[0].children.remove(1)  # pelvis.L's subtree cut off from the root: two trees


@pytest.mark.parametrize("change, message", [
    (strip_weights, "its skin has no weights"),
    (empty_animation, "has no frames"),
    (lambda g: setattr(g, "animations", []), "has no animation"),
    (joint_outside, "joints outside the hierarchy"),
    (second_root, "joints outside one hierarchy"),
])
def test_bad_skinned_sources_are_refused_by_name(change, message):
    with pytest.raises(InputError, match=message) as info:
        read_animated_source(edited(change), "char.glb")
    assert info.value.source == "char.glb"


def test_an_unskinned_glb_and_an_unknown_joint_are_refused():
    with pytest.raises(InputError, match="has no skin: an animated source must be a skinned glTF"):
        read_animated_source((SKINNED / "target_rest.glb").read_bytes(), "target_rest.glb")
    with pytest.raises(InputError, match="joints outside the hierarchy.*'tail'") as info:
        animated_source(CHARACTER.read_bytes(), "char.glb", joint_parts=b'{"root": "hips", "tail": "hips"}')
    assert info.value.source == "joint_parts"


def test_usd_reads_back_with_the_points_and_time_samples(tmp_path, animated):
    from pxr import Usd, UsdGeom
    skinned, seq = animated
    path = tmp_path / "walk.usdc"
    path.write_bytes(sequence_bytes(seq.frames[:5], skinned.faces, 30.0, "usdc"))
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Result/Mesh"))
    points = mesh.GetPointsAttr()
    assert points.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert stage.GetTimeCodesPerSecond() == 30.0 and UsdGeom.GetStageUpAxis(stage) == "Y"
    assert len(points.Get(3)) == 13718 and np.abs(np.array(points.Get(3)) - seq.frames[3]).max() < 1e-5
    assert len(mesh.GetFaceVertexIndicesAttr().Get()) == skinned.faces.size
    # one pose with UVs: no time samples, the UVs as primvars:st
    uv = skinned.rest[:, :2]
    path = tmp_path / "rest.usdc"  # a new file: usd-core maps the one it opened (rewriting it would crash it)
    path.write_bytes(usd_bytes(skinned.rest, skinned.faces, uvs=uv))
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Result/Mesh"))
    assert mesh.GetPointsAttr().GetTimeSamples() == []
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == "vertex" and np.abs(np.array(st.Get()) - uv).max() < 1e-6


def test_the_skinned_example_runs_end_to_end_through_the_cli(tmp_path, capsys):
    from pxr import Usd, UsdGeom
    out = tmp_path / "walk.usdc"
    rc = cli.main(["run", "--source-animated", str(CHARACTER), "--target-rest", str(SKINNED / "target_rest.glb"),
                   "--joint-parts", str(SKINNED / "joint_parts.json"), "--fps", "3", "--no-filter",
                   "--max-iters", "4", "--warm-iters", "1", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    stage = Usd.Stage.Open(str(out))  # held: a prim does not keep its stage alive
    points = UsdGeom.Mesh(stage.GetPrimAtPath("/Result/Mesh")).GetPointsAttr()
    assert points.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0] and len(points.Get(0)) == 13718
    # the big target's shape (its edge lengths), the walk's motion (where the source frame has gone)
    result = np.array(points.Get(3), dtype=np.float64)
    skinned, seq, _ = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name, fps=3.0)
    target = read_mesh(SKINNED / "target_rest.glb")[0]
    edges = np.concatenate([skinned.faces[:, [0, 1]], skinned.faces[:, [1, 2]], skinned.faces[:, [2, 0]]])

    def edge_error(V):
        lengths = np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
        target_lengths = np.linalg.norm(target[edges[:, 0]] - target[edges[:, 1]], axis=1)
        return np.mean(np.abs(lengths - target_lengths) / target_lengths)
    assert edge_error(result) < 0.3 * edge_error(seq.frames[3])
    assert np.linalg.norm(result.mean(0)[[0, 2]] - seq.frames[3].mean(0)[[0, 2]]) < 0.05

    rc = cli.main(["run", "--source-animated", str(SKINNED / "target_rest.glb"), "--target-rest",
                   str(SKINNED / "target_rest.glb"), "--out", str(out)])
    assert rc == 2 and "target_rest.glb: has no skin" in capsys.readouterr().err


def test_the_service_takes_a_skinned_source(client, api_url, one_worker, service_env, tmp_path):
    """``shape-transfer submit --source-animated ... --wait --out r.usdc`` (the README's flow) on the live
    service, then the refusals of the API itself."""
    out = tmp_path / "r.usdc"
    (tmp_path / "seq.json").write_text(json.dumps({"warm_max_iterations": 1, "warm_min_iterations": 1,
                                                   "quality_every": 0}))
    done = run_cli(["submit", "--source-animated", str(CHARACTER), "--target-rest", str(SKINNED / "target_rest.glb"),
                    "--joint-parts", str(SKINNED / "joint_parts.json"), "--fps", "3", "--no-filter",
                    "--sequence-options", str(tmp_path / "seq.json"), "--max-iters", "4",
                    "--options", json.dumps({**FAST, "max_iterations": 4, "min_iterations": 1}),
                    "--wait", "--out", str(out), "--quiet"],
                   {**service_env, "PYTHONPATH": str(REPO), "SHAPE_TRANSFER_URL": api_url}, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "finished, 4 frames at 3 fps" in done.stdout, done.stdout
    job = client.get(f"/v1/jobs/{done.stdout.split('job ')[1].split()[0]}").json()
    assert job["kind"] == "sequence" and job["frames"] == 4 and job["links"]["result_usdc"].endswith("result.usdc")
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.Open(str(out))  # held: a prim does not keep its stage alive
    points = UsdGeom.Mesh(stage.GetPrimAtPath("/Result/Mesh")).GetPointsAttr()
    assert len(points.GetTimeSamples()) == 4 and len(points.Get(2)) == 13718 and stage.GetTimeCodesPerSecond() == 3
    bind_pose = client.get(job["links"]["inputs"]["source_rest"])  # what the page shows as the source
    assert bind_pose.status_code == 200
    assert np.abs(read_mesh(bind_pose.content, "rest.glb")[0] - read_mesh(CHARACTER)[0]).max() < 1e-6

    files = {"source_animated": ("char.glb", CHARACTER.read_bytes()),
             "target_rest": ("big.glb", (SKINNED / "target_rest.glb").read_bytes())}
    unskinned = {**files, "source_animated": ("plain.glb", (SKINNED / "target_rest.glb").read_bytes())}
    r = client.post("/v1/jobs", files=unskinned)
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail["field"] == "source_animated" and detail["file"] == "plain.glb" and "has no skin" in detail["reason"]
    r = client.post("/v1/jobs", files={**files, "source_rest": ("rest.glb", CHARACTER.read_bytes())})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "source_rest"
    r = client.post("/v1/jobs", files={**files, "joint_parts": ("p.json", b'{"root": "hips", "tail": "hips"}')})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "joint_parts"
    assert "joints outside the hierarchy" in r.json()["detail"]["reason"]
    still = edited(lambda g: setattr(g, "animations", []))
    r = client.post("/v1/jobs", files={**files, "source_animated": ("still.glb", still)})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "source_animated"
    assert "has no animation" in r.json()["detail"]["reason"]


def resampled(interpolation: str) -> bytes:
    """The example with every sampler STEP, or CUBICSPLINE with zero tangents (each value between two zeros)."""
    def change(g):
        blob = bytearray(g.binary_blob())
        for sampler in g.animations[0].samplers:
            sampler.interpolation = interpolation
            if interpolation != "CUBICSPLINE":
                continue
            acc = g.accessors[sampler.output]
            view = g.bufferViews[acc.bufferView]
            width = {"VEC3": 3, "VEC4": 4}[acc.type]
            values = np.frombuffer(bytes(blob[view.byteOffset:view.byteOffset + view.byteLength]), np.float32)
            spline = np.zeros((acc.count, 3, width), np.float32)
            spline[:, 1] = values.reshape(acc.count, width)
            while len(blob) % 4:
                blob += b"\0"
            g.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=spline.nbytes))
            blob += spline.tobytes()
            acc.bufferView, acc.count = len(g.bufferViews) - 1, acc.count * 3
        g.buffers[0].byteLength = len(blob)
        g.set_binary_blob(bytes(blob))
    return edited(change)


def test_step_and_cubic_spline_samplers(animated):
    _, linear = animated
    at120 = {kind: read_animated_source(data, "c.glb", fps=120.0)[1].frames for kind, data in
             (("LINEAR", CHARACTER.read_bytes()), ("STEP", resampled("STEP")),
              ("CUBICSPLINE", resampled("CUBICSPLINE")))}
    for frames in at120.values():  # at the keyframes (every 4th sample) all three give the keyframes
        assert np.abs(frames[::4] - linear.frames).max() < 1e-5
    assert np.abs(at120["STEP"][2::4] - linear.frames[:-1]).max() < 1e-5  # STEP holds the earlier keyframe
    lo, hi = linear.frames[:-1], linear.frames[1:]

    def along(frames):  # median over the steps of how far along lo -> hi the quarter-step frames are
        return np.median(((frames - lo) * (hi - lo)).sum((1, 2)) / ((hi - lo) ** 2).sum((1, 2)))
    # a quarter of the way: LINEAR at 1/4, zero tangents ease in (Hermite h01(1/4) = 0.156)
    assert abs(along(at120["LINEAR"][1::4]) - 0.25) < 0.01
    assert abs(along(at120["CUBICSPLINE"][1::4]) - 0.15625) < 0.01
