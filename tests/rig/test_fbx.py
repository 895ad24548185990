"""FBX in and out through Blender's own importer and exporter (solver.io.fbx): the bundled studio characters made
FBX, read as the source and the target, retargeted and written as FBX, and Blender's FBX importer finds the
target's joints, the clip's frames, the skin and the delivered surface in it; without Blender, with a broken
file or a result FBX cannot hold, one line says why, before any solve."""
import json
import subprocess
from importlib.util import find_spec

import numpy as np
import pygltflib
import pytest
from scipy.spatial import cKDTree

import cli
from service_helpers import REPO
from solver.errors import InputError
from solver.io import fbx
from solver.io.sequences import read_sequence
from solver.io.skinning import read_animated_source, read_skinned

STUDIO = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
FPS, FRAMES, FRAME = 6, 6, 3  # the 24 keyframes at 24 fps resampled at 6 fps: 6 frames; the one compared


def blender_missing() -> str | None:
    """Why FBX cannot be converted here (solver.io.fbx's own lookup), or None."""
    try:
        fbx.blender_python("FBX")
    except InputError as exc:
        return exc.reason
    return None


needs_blender = pytest.mark.skipif(blender_missing() is not None, reason=f"{blender_missing()} (CI installs it)")


@pytest.fixture(scope="module")
def studio_fbx(tmp_path_factory) -> dict:
    """{name: path} of the studio characters as FBX, exported by Blender from their GLBs (24 fps)."""
    folder = tmp_path_factory.mktemp("studio_fbx")
    paths = {}
    for name in ("character", "target"):
        paths[name] = folder / f"{name}.fbx"
        paths[name].write_bytes(fbx.glb_to_fbx((STUDIO / f"{name}.glb").read_bytes(), 24, paths[name].name))
    return paths


@pytest.fixture(scope="module")
def round_trip(studio_fbx, tmp_path_factory) -> dict:
    """``run --source-animated character.fbx --target-rest target.fbx --out result.fbx``: the paths of the result
    and of the skeletal GLB the command exported it from (kept on its way to Blender), and what Blender's FBX
    importer made of the result at frame FRAME (tests/rig/blender_import.py)."""
    folder = tmp_path_factory.mktemp("fbx_round_trip")
    out, glb = folder / "result.fbx", folder / "result.glb"

    def kept(data: bytes, fps: float, source: str) -> bytes:
        glb.write_bytes(data)
        return fbx.glb_to_fbx(data, fps, source)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("cli.local.glb_to_fbx", kept)
        assert cli.main(["run", "--source-animated", str(studio_fbx["character"]), "--target-rest",
                         str(studio_fbx["target"]), "--fps", str(FPS), "--out", str(out), "--quiet"]) == 0
    found = folder / "blender.json"
    # the FBX importer's default puts the clip's frame 0 on Blender's frame 1
    subprocess.run([fbx.blender_python("FBX"), str(REPO / "tests" / "rig" / "blender_import.py"), str(out),
                    str(FPS), str(FRAME + 1), str(found)], check=True, capture_output=True, timeout=300)
    return {"fbx": out, "glb": glb, "found": json.loads(found.read_text())}


@needs_blender
def test_an_fbx_source_is_read_as_its_glb_is(studio_fbx):
    """The studio character through GLB -> FBX -> GLB (Blender both ways) skins to the same frames: the same 52
    joints, 24 keyframes at 24 fps, every vertex within 0.01 mm (the files' float32)."""
    glb = read_animated_source((STUDIO / "character.glb").read_bytes(), "character.glb")
    converted = fbx.fbx_to_glb(studio_fbx["character"], "character.fbx")
    again = read_animated_source(converted, "character.fbx.glb")
    assert again[0].joint_names == glb[0].joint_names
    assert again[1].fps == glb[1].fps == 24.0 and again[1].frames.shape == glb[1].frames.shape
    for k in (0, 12, 23):  # the file's vertex order is Blender's: compared as point sets
        assert cKDTree(glb[1].frames[k]).query(again[1].frames[k])[0].max() < 1e-5


@needs_blender
def test_the_fbx_result_has_the_targets_joints_and_the_clips_frames(round_trip):
    """Blender's FBX importer finds one armature with the target's 52 joints, one take of the clip ('retargeted',
    6 frames at 6 fps, every bone keyed on every frame), the meshes parented to it, skinned by vertex groups
    named by its joints, the correctives as shape keys with their weights keyed over the same frames."""
    found = round_trip["found"]
    target = read_skinned((STUDIO / "target.glb").read_bytes(), "target.glb")
    [armature] = found["armatures"]
    assert sorted(armature["bone_names"]) == sorted(target.joint_names)
    assert found["fps"] == FPS
    actions = {a["name"]: a for a in found["actions"]}
    assert actions[f"{armature['name']}|retargeted"]["keys"] == [FRAMES]
    assert {tuple(a["frame_range"]) for a in found["actions"]} == {(1.0, float(FRAMES))}
    weighted = {target.joint_names[j] for j in np.unique(target.weights.nonzero()[1])}
    assert set().union(*(m["vertex_groups"] for m in found["meshes"])) == weighted
    shapes = {m.name: len(m.primitives[0].targets or []) for m in pygltflib.GLTF2.load(str(round_trip["glb"])).meshes}
    assert sorted(m["name"] for m in found["meshes"]) == sorted(shapes) == ["Armor", "Body"]
    for mesh in found["meshes"]:
        assert mesh["parent"] == armature["name"] and "ARMATURE" in mesh["modifiers"]
        assert mesh["shape_keys"] == 1 + shapes[mesh["name"]] > 1  # the basis and the correctives
    assert len(found["actions"]) == 1 + len(found["meshes"])  # the bones' and each mesh's shape keys'


@needs_blender
def test_the_fbx_result_plays_the_glb_results_frames(round_trip):
    """At frame FRAME, Blender's evaluated FBX meshes (armature and shape keys) and the frame the skeletal GLB
    delivers (our reader: skinned, morph targets applied) are the same surface within 0.05 mm, both ways."""
    points = np.concatenate([np.asarray(p) for p in round_trip["found"]["points"]])
    points = np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)  # Blender's Z up to glTF's Y up
    delivered = read_sequence(round_trip["glb"])
    assert delivered.frames.shape[0] == FRAMES and delivered.fps == FPS
    ours = delivered.frames[FRAME]
    assert cKDTree(ours).query(points)[0].max() < 5e-5 and cKDTree(points).query(ours)[0].max() < 5e-5


def test_without_blender_an_fbx_is_refused_in_one_line(monkeypatch, capsys, tmp_path):
    """No Blender (no setting, no .venv-blender, no bpy here): an .fbx input, or an .fbx --out, is refused with
    exit 2 and one line naming the file and what to install, before anything is solved or written."""
    if find_spec("bpy") is not None:
        pytest.skip("bpy is installed in this Python: Blender is never missing here")
    monkeypatch.delenv("SHAPE_TRANSFER_BLENDER_PYTHON", raising=False)
    monkeypatch.setattr(fbx, "CHECKOUT_PYTHON", tmp_path / "no-venv-blender" / "python")
    source = tmp_path / "character.fbx"
    source.write_bytes(b"Kaydara FBX Binary  \x00")
    runs = {"character.fbx": ["--source-animated", str(source), "--target-rest", str(STUDIO / "target.glb"),
                              "--out", str(tmp_path / "result.glb")],
            "result.fbx": ["--source-animated", str(STUDIO / "character.glb"), "--target-rest",
                           str(STUDIO / "target.glb"), "--fps", "2", "--out", str(tmp_path / "result.fbx")]}
    for name, argv in runs.items():
        assert cli.main(["run", *argv, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"{name}: FBX is read and written by Blender (bpy), which is not installed: " \
                                  "run `make blender`" in err[0], err
    assert not list(tmp_path.glob("result.*"))


@needs_blender
def test_a_broken_fbx_or_a_slow_blender_is_one_line(studio_fbx, monkeypatch, capsys, tmp_path):
    """A file Blender cannot import is named with Blender's reason; a conversion past
    SHAPE_TRANSFER_BLENDER_TIMEOUT is stopped and named with it; exit 2, one line, no traceback."""
    broken = tmp_path / "broken.fbx"
    broken.write_bytes(b"not an FBX at all\n" * 10)
    target = ["--target-rest", str(STUDIO / "target.glb"), "--out", str(tmp_path / "out.glb"), "--quiet"]
    assert cli.main(["run", "--source-animated", str(broken), *target]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0] == ("shape-transfer: error: broken.fbx: Blender could not convert it: ASCII FBX "
                                        f"files are not supported '{broken}'")
    monkeypatch.setenv("SHAPE_TRANSFER_BLENDER_TIMEOUT", "0.2")
    assert cli.main(["run", "--source-animated", str(studio_fbx["character"]), *target]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["shape-transfer: error: character.fbx: Blender took longer than 0.2 s to convert it "
                   "(SHAPE_TRANSFER_BLENDER_TIMEOUT)"]


@needs_blender
def test_an_fbx_out_needs_a_skeleton_and_a_whole_frame_rate(capsys, tmp_path):
    """--out .fbx is the result on the target's skeleton: vertex animation (--rig-out vertex) is refused, and so
    is a clip whose frame rate is not whole, before the solve."""
    inputs = ["--source-animated", str(STUDIO / "character.glb"), "--target-rest", str(STUDIO / "target.glb"),
              "--out", str(tmp_path / "result.fbx"), "--quiet"]
    for more, reason in ((["--rig-out", "vertex"], "an .fbx result is animation of the target's skeleton"),
                         (["--fps", "7.5"], "an FBX clip is written at a whole frame rate, this one runs at 7.5 "
                                            "fps: give --fps")):
        assert cli.main(["run", *inputs, *more]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"shape-transfer: error: {tmp_path / 'result.fbx'}: {reason}")
    assert not (tmp_path / "result.fbx").exists()
