"""Mesh reading keeps vertex order; bad files and mismatched inputs get one clear message."""
import json
import os

import numpy as np
import pytest

from solver.errors import InputError
from solver.io.meshes import mesh_bytes, read_mesh, write_mesh
from solver.io.inputs import file_at, read_inputs
from solver.io.transfer_inputs import validate_inputs
from solver_cases import case


@pytest.fixture(scope="module")
def body():
    c = case("arms_down_thin_to_big")
    return c.meshes["source_rest"], c.faces, c.segmentation


@pytest.mark.parametrize("ext", ["obj", "ply", "glb", "off"])
def test_round_trip_keeps_vertex_order(tmp_path, body, ext):
    V, F, _ = body
    path = tmp_path / f"body.{ext}"
    if ext == "off":
        path.write_bytes(_off(V, F))
    else:
        write_mesh(path, V, F)
    V2, F2 = read_mesh(path)
    assert V2.shape == V.shape and np.array_equal(F2, F)
    assert np.abs(V2 - V).max() < 1e-5


def test_written_results_get_the_usual_file_mode(tmp_path, body):
    """A result is written atomically through a temporary file (0o600), but lands with the mode a new file gets
    (0o666 less the umask), or keeps the mode of the file it replaces."""
    V, F, _ = body
    old = os.umask(0o022)
    try:
        write_mesh(tmp_path / "new.ply", V, F)
        replaced = tmp_path / "old.ply"
        replaced.write_bytes(b"")
        replaced.chmod(0o640)
        write_mesh(replaced, V, F)
    finally:
        os.umask(old)
    assert (tmp_path / "new.ply").stat().st_mode & 0o777 == 0o644
    assert replaced.stat().st_mode & 0o777 == 0o640


def _off(V, F) -> bytes:
    lines = ["OFF", f"{len(V)} {len(F)} 0"] + [f"{x:.7f} {y:.7f} {z:.7f}" for x, y, z in V]
    lines += [f"3 {a} {b} {c}" for a, b, c in F]
    return ("\n".join(lines) + "\n").encode()


def test_obj_with_per_corner_uvs_keeps_its_vertices():
    """A vertex used with two UVs must not be split: the file's vertex order is the correspondence."""
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n" \
          b"f 1/1 2/2 3/3\nf 2/5 4/4 3/3\n"
    V, F = read_mesh(obj, "uv.obj")
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    assert np.array_equal(F, [[0, 1, 2], [1, 3, 2]])


@pytest.mark.parametrize("data,name,words", [
    (b"", "empty.ply", "empty"),
    (b"hello, I am not a mesh", "notes.obj", "no triangle"),
    (b"glTF\x02\x00\x00\x00\xff\xff", "cut.glb", "readable GLB"),
    (b"v 0 0 0\n", "mesh.stl", "unsupported"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n", "past.obj", "face 2 (line 5) names vertex 9, the file has 3"),
])
def test_unreadable_files_name_the_file(data, name, words):
    with pytest.raises(InputError) as err:
        read_mesh(data, name)
    assert str(err.value).startswith(name) and words in str(err.value)


def test_vertex_count_mismatch_message(tmp_path, body):
    V, F, seg = body
    write_mesh(tmp_path / "source_rest.ply", V, F)
    keep = F.max(axis=1) < len(V) - 1
    write_mesh(tmp_path / "source_pose.ply", V[:-1], F[keep])
    write_mesh(tmp_path / "target_rest.ply", V, F)
    (tmp_path / "seg.json").write_text(json.dumps(seg))
    with pytest.raises(InputError) as err:
        read_inputs({field: file_at(tmp_path / name) for field, name in (
            ("source_rest", "source_rest.ply"), ("source_pose", "source_pose.ply"),
            ("target_rest", "target_rest.ply"), ("segmentation", "seg.json"))})
    assert str(err.value) == f"source_pose.ply: {len(V) - 1} vertices, source_rest.ply has {len(V)}"


def _meshes(V, F, **replace):
    m = {"source_rest": (V, F), "source_pose": (V, F), "target_rest": (V, F)}
    m.update(replace)
    return m


def test_nan_and_face_errors(body):
    V, F, seg = body
    bad = V.copy()
    bad[7, 1] = np.nan
    with pytest.raises(InputError, match=r"^target_rest: vertex 7 has a non-finite coordinate"):
        validate_inputs(_meshes(V, F, target_rest=(bad, F)), seg)
    F2 = F.copy()
    F2[3, 0] = len(V) + 5
    with pytest.raises(InputError, match="^source_pose: face index .* out of range"):
        validate_inputs(_meshes(V, F, source_pose=(V, F2)), seg)
    far = V.copy()
    far[3] = [1e30, 0.0, 0.0]  # was "27420 of 27420 faces are degenerate"
    with pytest.raises(InputError, match=r"^source_pose: vertex 3 lies at \(1e\+30, 0, 0\).*a stray vertex"):
        validate_inputs(_meshes(V, F, source_pose=(far, F)), seg)
    F3 = F.copy()
    F3[10] = F3[11]
    with pytest.raises(InputError, match="^source_pose: face 10 differs from source_rest"):
        validate_inputs(_meshes(V, F, source_pose=(V, F3)), seg)
    # target_rest may have faces of its own: it is fitted first (solver.registration.target), so it waits as its own mesh
    other = validate_inputs(_meshes(V, F, target_rest=(V, F3)), seg)
    assert other.other_topology and other.target_rest is None and np.array_equal(other.target.faces, F3)


@pytest.mark.parametrize("edit,words", [
    (lambda s: s.update(labels=s["labels"][:-3]), "'labels' has"),
    (lambda s: s.update(labels=[0] * len(s["labels"])), "has no vertices"),
    (lambda s: s.update(labels=["nope"] + [s["parts"][i] for i in s["labels"][1:]]), "unknown part"),
    (lambda s: s.update(parents={**s["parents"], "head": "foot_l"}), "does not touch its parent"),
    (lambda s: s.update(parents={k: v for k, v in s["parents"].items() if k != "neck"}), "exactly one root"),
])
def test_segmentation_errors(body, edit, words):
    V, F, seg = body
    seg = json.loads(json.dumps(seg))
    edit(seg)
    with pytest.raises(InputError) as err:
        validate_inputs(_meshes(V, F), seg, "seg.json")
    assert str(err.value).startswith("seg.json: ") and words in str(err.value)


@pytest.mark.parametrize("count", [1, 200])
def test_faces_repeating_a_vertex_are_refused_naming_the_face(tmp_path, count):
    """One such face crashed the part tree's nested dissection (``free(): invalid size``) or made it spin."""
    from solver_cases import case, run
    c = case("hands_on_hips_thin_to_big")
    F = c.faces.copy()
    F[:count, 2] = F[:count, 1]
    paths = {}
    for field in ("source_rest", "source_pose", "target_rest"):
        paths[field] = tmp_path / f"{field}.ply"
        paths[field].write_bytes(mesh_bytes(c.meshes[field], F, "ply"))
    (tmp_path / "seg.json").write_text(json.dumps(c.segmentation))
    done = run("run", "--source-rest", paths["source_rest"], "--source-pose", paths["source_pose"], "--target-rest",
               paths["target_rest"], "--segmentation", tmp_path / "seg.json", "--out", tmp_path / "r.ply")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    a, b, _ = c.faces[0]
    assert f"source_rest.ply: face 0 repeats vertex {b} ({a} {b} {b}; {count} such faces)" in done.stderr
