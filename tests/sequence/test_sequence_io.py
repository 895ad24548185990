"""Sequence files: npz, zip and glTF morph targets in and out, with errors naming the file and the frame."""
import io
import json
import zipfile

import numpy as np
import pytest

from solver.errors import InputError
from solver.io.meshes import mesh_bytes
from solver.io.sequences import (animated_glb, check_sequence_template, encode_frame_deltas, npz_bytes,
                                read_sequence, write_sequence, zip_bytes)
from service_helpers import gltf_report

# an octahedron, moved a little every frame
V0 = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
FRAMES = np.stack([V0 * (1 + 0.1 * k) + [0.05 * k, 0, 0] for k in range(7)])


def test_npz_round_trip_and_compact_deltas():
    back = read_sequence(npz_bytes(FRAMES, F, 24.0), "walk.npz")
    assert back.fps == 24.0 and np.array_equal(back.faces, F) and np.allclose(back.frames, FRAMES, atol=1e-6)
    first, deltas = encode_frame_deltas(FRAMES)
    buf = io.BytesIO()
    np.savez(buf, first_frame=first, frame_deltas=deltas)
    assert deltas.dtype == np.float16
    assert np.abs(read_sequence(buf.getvalue(), "d.npz").frames - FRAMES).max() < 1e-3


def test_zip_round_trip_in_natural_order_and_bad_frame_named(tmp_path):
    back = read_sequence(zip_bytes(FRAMES, F, "obj"), "frames.zip")
    assert np.allclose(back.frames, FRAMES, atol=1e-6) and np.array_equal(back.faces, F)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:  # frame_10 after frame_2; hidden and __MACOSX entries skipped
        for k in (10, 2, 1):
            z.writestr(f"seq/frame_{k}.ply", mesh_bytes(FRAMES[k % 7], F, "ply"))
        z.writestr("__MACOSX/seq/._frame_1.ply", b"junk")
    assert np.allclose(read_sequence(buf.getvalue(), "s.zip").frames, FRAMES[[1, 2, 3]], atol=1e-6)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k in range(4):
            V = FRAMES[k] if k != 3 else np.vstack([FRAMES[k], [[0, 0, 0]]])
            z.writestr(f"f{k:02d}.obj", mesh_bytes(V, F, "obj"))
    with pytest.raises(InputError) as err:
        read_sequence(buf.getvalue(), "walk.zip")
    assert "walk.zip: frame 3 (f03.obj)" in err.value.source and f"{len(V0) + 1} vertices" in err.value.reason


def test_template_mismatch_and_garbage_are_input_errors():
    seq = read_sequence(npz_bytes(FRAMES, F, 30), "walk.npz")
    with pytest.raises(InputError, match="frame 0 has 6 vertices, source_rest has 13718"):
        check_sequence_template(seq, 13718, F, "walk.npz")
    for name, data in (("x.npz", b"not a zip"), ("x.zip", b"nope"), ("x.glb", b"glTF junk"), ("x.fbx", b"")):
        with pytest.raises(InputError):
            read_sequence(data, name)
    bad = FRAMES.copy()
    bad[4, 2, 1] = np.nan
    with pytest.raises(InputError, match="frame 4 has non-finite"):
        read_sequence(npz_bytes(bad, F, 30), "n.npz")


def test_animated_glb_round_trip_validates(tmp_path):
    path = tmp_path / "anim.glb"
    write_sequence(path, FRAMES, F, 12.0)
    report = gltf_report(path)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]
    assert report["info"]["animationCount"] == 1 and report["info"]["version"] == "2.0"
    back = read_sequence(path)
    assert back.fps == 12.0 and np.array_equal(back.faces, F)
    assert np.allclose(back.frames, FRAMES, atol=1e-5)


def test_glb_morph_targets_without_animation_give_one_frame_per_target():
    """Blender shape keys exported without an action: base + each target is a frame."""
    import pygltflib as g
    data = animated_glb(FRAMES[:3], F, 30.0, normals=False)
    gltf = g.GLTF2.load_from_bytes(data)
    gltf.animations = []
    out = b"".join(gltf.save_to_bytes())
    back = read_sequence(out, "keys.glb")
    assert back.fps is None and np.allclose(back.frames, FRAMES[1:3], atol=1e-6)
    gltf.meshes[0].primitives[0].targets = None
    with pytest.raises(InputError, match="no mesh with morph targets"):
        read_sequence(b"".join(gltf.save_to_bytes()), "static.glb")


def test_animated_glb_plays_in_three_js(tmp_path):
    import subprocess

    from service_helpers import REPO, require_node
    node = require_node("three")
    path = tmp_path / "anim.glb"
    write_sequence(path, FRAMES, F, 12.0)
    out = subprocess.run([node, str(REPO / "tests" / "js" / "three_play.mjs"), str(path), "0", str(0.5 / 12), "0.25"],
                         capture_output=True, text=True, check=True, timeout=60, cwd=REPO)
    played = json.loads(out.stdout)
    assert abs(played["duration"] - 6 / 12) < 1e-6 and played["vertices"] == len(V0)
    assert set(played["morphAttributes"]) == {"position", "normal"}
    w0, w_half, w3 = (np.array(w) for w in played["influences"])
    assert not w0.any()  # frame 0 is the base mesh
    assert np.allclose(w_half, np.eye(6)[0] * 0.5, atol=1e-6)  # half-way to frame 1: linear blend
    assert np.allclose(w3, np.eye(6)[2], atol=1e-6)  # frame 3 = morph target 2
