"""The result on the target's own skeleton (solver.rig, solver.rig.skeletal_glb): a skinned clip's joints are
found again from its frames alone, what skinning cannot reach is corrected within the tolerance, and the file
is the target's own with one clip that validators, our reader and the frames agree on."""
import json

import numpy as np
import pytest

from service_helpers import REPO, gltf_report
from solver.errors import InputError
from solver.io.sequences import animated_glb, read_sequence
from solver.rig.skeletal_glb import skeletal_glb
from solver.io.skinning import read_animated_source, skin_frames, skinning_matrices
from solver.rig.delivery import PLANTED_SHARE, Holds, rigid_pieces, skeletal_result, target_rig
from solver.rig.joint_fit import fit_joints

STUDIO = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
TOLERANCE = 0.001  # m


@pytest.fixture(scope="module")
def clip():
    """(file bytes, skinned target, its own HandOnHip clip skinned (24, n, 3), welded)."""
    data = (STUDIO / "target.glb").read_bytes()
    skinned, frames, _ = read_animated_source(data, "target.glb", animation="HandOnHip")
    return data, skinned, frames.frames


def belly_bump(rest: np.ndarray) -> np.ndarray:
    """(n,) a 4 cm Gaussian over the front of the belly, 1 at its centre."""
    centre = rest[np.argmax(rest[:, 1] * (np.abs(rest[:, 2] - np.median(rest[:, 2])) < 0.05))]  # front, mid-height
    return np.exp(-np.sum((rest - centre) ** 2, axis=1) / (2 * 0.04 ** 2))


def dented(skinned, frames: np.ndarray) -> np.ndarray:
    """The clip with what skinning cannot give: a belly pressed in 6 mm over frames 10-15, and every frame's
    arms 3 mm longer than the bones make them (a solve's stretch), growing over the clip."""
    out = frames.copy()
    rest = skinned.rest
    out[10:16] -= 0.006 * belly_bump(rest)[None, :, None] * np.array([0.0, 1.0, 0.0])
    arm = np.abs(rest[:, 0]) > 0.3
    grow = np.linspace(0.0, 0.003, len(frames))[:, None, None]
    out[:, arm] += grow * np.sign(rest[arm, 0])[None, :, None] * np.array([1.0, 0.0, 0.0])
    return out


def test_the_joints_of_a_skinned_clip_are_found_again_from_its_frames(clip):
    _, skinned, frames = clip
    fit = fit_joints(skinned, frames)
    assert fit.moved.sum() >= 0.9 * len(fit.moved)  # (a finger tip's joint carries nothing)
    again = skin_frames(skinned, skinning_matrices(skinned, fit.trs))
    gap = np.linalg.norm(again - frames, axis=2)
    # (not exactly: a vertex shared with a joint not yet fitted is taken to move with the one being fitted)
    assert gap.mean() < 0.0015 and np.percentile(gap, 99) < 0.006
    still = fit_joints(skinned, np.repeat(skinned.rest[None], 3, axis=0))  # the rest pose is found exactly
    assert np.abs(skin_frames(skinned, skinning_matrices(skinned, still.trs)) - skinned.rest).max() < 1e-9


def test_correctives_bring_what_skinning_misses_within_the_tolerance(clip):
    _, skinned, frames = clip
    wanted = dented(skinned, frames)
    result = skeletal_result(skinned, wanted, TOLERANCE)
    assert max(r["skeletal_max_mm"] for r in result.residual) > 5.0  # skinning alone misses the dent
    assert max(r["delivered_max_mm"] for r in result.residual) <= 1000 * TOLERANCE + 1e-6
    assert np.linalg.norm(result.frames - wanted, axis=2).max() <= TOLERANCE + 1e-9
    weights = result.correctives.weights
    pieces = len(np.unique(rigid_pieces(skinned)[rigid_pieces(skinned) >= 0]))  # the armour shells, the eyes
    assert 0 < result.correctives.count <= len(frames) + 12 + 13 * pieces
    assert weights.min() >= 0.0 and weights.max() <= 1.0


def test_a_corrective_is_only_where_and_when_it_is_needed(clip):
    """A still clip (its joints found exactly) with the belly pressed in on frames 10-15: the correctives move
    the pressed vertices only, on those frames only."""
    _, skinned, _ = clip
    bump = belly_bump(skinned.rest)
    wanted = np.repeat(skinned.rest[None], 24, axis=0)
    wanted[10:16] -= 0.006 * bump[None, :, None] * np.array([0.0, 1.0, 0.0])
    result = skeletal_result(skinned, wanted, TOLERANCE)
    assert np.linalg.norm(result.frames - wanted, axis=2).max() <= TOLERANCE + 1e-9
    moved = result.correctives.vertices
    assert 0 < len(moved) and (0.006 * bump[moved] > TOLERANCE).all()  # only what is pressed beyond 1 mm
    offsets = np.abs(result.correctives.offsets(len(skinned.rest))).max(axis=(1, 2))
    assert (offsets[10:16] > 0.1 * TOLERANCE).all() and offsets[:10].max() < 1e-12 and offsets[16:].max() < 1e-12


def test_a_planted_foot_stays_put_and_nothing_sinks_into_the_floor(clip):
    """Correctives hold what the solve planted (a sole on the floor that does not move) to a tenth of a
    millimetre, not 1 mm, so the delivered foot does not slide; and no vertex within the tolerance is let under
    the floor."""
    _, skinned, frames = clip
    wanted = dented(skinned, frames)
    up = np.array([0.0, 1.0, 0.0])  # (glTF's)
    ground = float((wanted @ up).min())
    planted = wanted[0] @ up - ground < 0.005  # the soles, locked where frame 0 has them (as the solve locks them)
    wanted[:, planted] = wanted[0, planted]
    assert planted.sum() > 50
    result = skeletal_result(skinned, wanted, TOLERANCE, Holds(up, ground, 0.01))
    gap = np.linalg.norm(result.frames - wanted, axis=2)
    assert gap[:, planted].max() <= PLANTED_SHARE * TOLERANCE + 1e-9  # within 0.1 mm, not 1 mm
    assert gap.max() > 0.5 * TOLERANCE  # (elsewhere the tolerance is used)
    assert ((result.frames @ up) >= np.minimum(wanted @ up, ground) - 1e-9).all()


def test_the_skeletal_file_is_the_targets_own_with_one_clip(clip, tmp_path):
    """Validates, keeps the target's meshes, skin and materials, keys every joint's rotation and the root's
    translation, and reads back (skinned with its correctives) as the delivered frames; smaller than the same
    frames as vertex animation."""
    import pygltflib
    data, skinned, frames = clip
    result = skeletal_result(skinned, dented(skinned, frames), TOLERANCE)
    path = tmp_path / "result.glb"
    path.write_bytes(skeletal_glb(data, "target.glb", skinned, result, 24.0))
    report = gltf_report(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    before, after = pygltflib.GLTF2.load_from_bytes(data), pygltflib.GLTF2.load(str(path))
    assert len(after.meshes) == len(before.meshes) and len(after.skins) == len(before.skins)
    assert len(after.materials or []) == len(before.materials or [])
    assert [a.name for a in after.animations] == ["retargeted"]
    channels = after.animations[0].channels
    joints = set(skinned.joint_nodes.tolist())
    rotated = {c.target.node for c in channels if c.target.path == "rotation"}
    moved = {c.target.node for c in channels if c.target.path == "translation"}
    assert rotated == joints and moved == {int(skinned.joint_nodes[np.flatnonzero(skinned.joint_parents < 0)[0]])}
    assert any(c.target.path == "weights" for c in channels)
    back = read_sequence(path)
    assert back.fps == 24.0 and back.frames.shape == (24, len(skinned.weld.of), 3)
    assert np.abs(back.frames - skinned.weld.unwelded(result.frames)).max() < 2e-5  # float32 keys and shapes
    vertex = animated_glb(skinned.weld.unwelded(result.frames), skinned.weld.file_faces, 24.0)
    assert path.stat().st_size < 0.5 * len(vertex)


def test_a_target_with_no_skin_cannot_take_a_skeletal_result():
    import trimesh
    from solver.io.skinning import character_mesh
    data = trimesh.Trimesh(*character_mesh((STUDIO / "target.glb").read_bytes(), "target.glb")[:2],
                           process=False).export(file_type="glb")
    assert target_rig(data, "plain.glb", "auto") is None and target_rig(data, "plain.glb", "vertex") is None
    with pytest.raises(InputError, match="plain.glb.*has no skin"):
        target_rig(data, "plain.glb", "skeletal")


def test_the_command_line_refuses_a_skeletal_result_with_no_skeleton_to_put_it_on_before_solving(tmp_path, capsys):
    """A sequence of frames (no skinned source) onto a mesh with no skin: one line naming the file, at once."""
    import cli
    plain = REPO / "examples" / "skinned" / "walk_thin_to_big" / "target_rest.glb"
    args = ["run", "--case", str(REPO / "examples" / "sequences" / "walk_thin_to_big"), "--target-rest", str(plain),
            "--out", str(tmp_path / "out.glb"), "--quiet"]
    assert cli.main(args + ["--rig-out", "skeletal"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "target_rest.glb: has no skin" in err[0] and "skinned source" in err[0]
    assert not (tmp_path / "out.glb").exists()


def test_a_bare_mesh_comes_back_rigged_with_the_sources_skeleton(tmp_path):
    """anny's skinned walk onto a remeshed bare body (8,234 vertices, another mesh: fitted), --rig-out skeletal:
    the result carries anny's 104 joints, every vertex's weights sum to 1, the skinned bind pose is the target's
    rest, and the clip on that rig is the solved walk within the tolerance."""
    import cli
    from solver.io.meshes import read_mesh
    from solver.io.skinning import read_skinned
    from solver.mesh import vertex_adjacency
    walk = REPO / "examples" / "skinned" / "walk_thin_to_big"
    target = REPO / "examples" / "targets" / "hands_on_hips_thin_to_big_remeshed.glb"
    out, report = tmp_path / "walk.glb", tmp_path / "report.json"
    assert cli.main(["run", "--source-animated", str(walk / "character.glb"), "--joint-parts",
                     str(walk / "joint_parts.json"), "--target-rest", str(target), "--fps", "5", "--rig-out",
                     "skeletal", "--out", str(out), "--report", str(report), "--quiet"]) == 0
    rigged = read_skinned(out.read_bytes(), "walk.glb")
    V, _ = read_mesh(target)
    assert len(rigged.joint_names) == 104 and rigged.joint_names[:2] == read_skinned(
        (walk / "character.glb").read_bytes(), "character.glb").joint_names[:2]
    assert np.abs(np.asarray(rigged.weights.sum(axis=1)).ravel() - 1.0).max() < 1e-6
    # smoothed: no vertex's weights switch joint from its neighbour's (the closest points alone jump wholly, a
    # change of 1.41 across 1 % of the edges)
    edges = vertex_adjacency(rigged.faces, len(rigged.rest)).tocoo()
    change = rigged.weights.tocsr()[edges.row] - rigged.weights.tocsr()[edges.col]
    assert np.percentile(np.sqrt(np.asarray(change.multiply(change).sum(axis=1)).ravel()), 99) < 0.5
    assert np.abs(rigged.weld.unwelded(rigged.rest) - V).max() < 1e-5  # bound where the target rests
    import igl
    joints = rigged.doc.world_matrices()[0][rigged.joint_nodes][:, :3, 3]
    inside = np.abs(igl.fast_winding_number(rigged.rest, rigged.faces, joints)) > 0.5
    assert inside.mean() >= 0.95, [rigged.joint_names[j] for j in np.flatnonzero(~inside)]  # (102 of 104)
    rig = json.loads(report.read_text())["rig"]
    assert rig["joints"] == 104 and rig["skeletal_mean_mm"] < 10.0 and rig["delivered_max_mm"] <= 1.0 + 1e-6
    assert read_sequence(out).frames.shape[1:] == V.shape
    assert gltf_report(out)["issues"]["numErrors"] == 0


BLENDER = REPO / ".venv-blender" / "bin" / "python"


@pytest.mark.skipif(not BLENDER.exists(), reason="Blender's bpy is not installed: `make blender` (CI installs it)")
def test_blender_imports_an_armature_with_an_action_and_plays_the_delivered_frames(clip, tmp_path):
    """Blender's own glTF importer (bpy 4.2): one armature with the target's joints, one action over the clip's
    frames, the meshes parented to it and skinned by it, the correctives as shape keys; its evaluated mesh at a
    frame is the delivered frame."""
    import subprocess
    import pygltflib
    from scipy.spatial import cKDTree
    data, skinned, frames = clip
    result = skeletal_result(skinned, dented(skinned, frames), TOLERANCE)
    path = tmp_path / "result.glb"
    path.write_bytes(skeletal_glb(data, "target.glb", skinned, result, 24.0))
    out = tmp_path / "blender.json"
    subprocess.run([str(BLENDER), str(REPO / "tests" / "rig" / "blender_import.py"), str(path), "24", "12", str(out)],
                   check=True, capture_output=True, timeout=300)
    found = json.loads(out.read_text())
    assert [a["bones"] for a in found["armatures"]] == [len(skinned.joint_names)]
    assert {tuple(a["frame_range"]) for a in found["actions"]} == {(0.0, 23.0)}
    armature = found["armatures"][0]["name"]
    assert len(found["meshes"]) == 2  # the body and the armour
    gltf = pygltflib.GLTF2.load_from_bytes(path.read_bytes())
    targets = {m.name: len(m.primitives[0].targets or []) for m in gltf.meshes}  # each mesh: the shapes moving it
    assert sum(targets.values()) >= result.correctives.count and min(targets.values()) > 0
    for mesh in found["meshes"]:
        assert mesh["parent"] == armature and "ARMATURE" in mesh["modifiers"]
    assert sorted(m["shape_keys"] - 1 for m in found["meshes"]) == sorted(targets.values())  # (and each a basis)
    points = np.concatenate([np.asarray(p) for p in found["points"]])
    points = np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)  # Blender's Z up to glTF's Y up
    ours = skinned.weld.unwelded(result.frames[12])
    assert len(points) == len(ours)
    assert cKDTree(ours).query(points)[0].max() < 2e-5 and cKDTree(points).query(ours)[0].max() < 2e-5


def test_anny_walks_on_the_big_bodys_own_skeleton(tmp_path):
    """examples/skinned: the thin body's walk onto the big body rigged with anny's 104 bones (target_skinned.glb),
    end to end: the result is the big body's own file with its joints animated, within 1 mm of the solved frames
    with its correctives (10 mm without), and the delivered frames keep the solver's bars."""
    import cli
    import pygltflib
    walk = REPO / "examples" / "skinned" / "walk_thin_to_big"
    out, report = tmp_path / "walk.glb", tmp_path / "report.json"
    assert cli.main(["run", "--source-animated", str(walk / "character.glb"), "--joint-parts",
                     str(walk / "joint_parts.json"), "--target-rest", str(walk / "target_skinned.glb"), "--fps", "5",
                     "--out", str(out), "--report", str(report), "--quiet"]) == 0
    rep = json.loads(report.read_text())
    rig, summary = rep["rig"], rep["quality"]["summary"]
    assert rig["joints"] == 104 and rig["skeletal_mean_mm"] < 10.0 and rig["delivered_max_mm"] <= 1.0 + 1e-6
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0 and summary["below_ground_vertices"]["worst"] == 0
    assert summary["ground_kept_fraction"]["worst"] == 1.0 and rep["temporal"]["foot_sliding_mm"]["max"] <= 1.0
    gltf = pygltflib.GLTF2.load(str(out))
    assert [a.name for a in gltf.animations] == ["retargeted"] and len(gltf.skins[0].joints) == 104
    assert read_sequence(out).frames.shape == (rep["frames"], 13718, 3)


def test_the_usd_result_is_usdskel_and_skins_to_the_delivered_frames(clip, tmp_path):
    """result.usdc of a skeletal result: a Skeleton with the target's joints, a SkelAnimation, the mesh bound to
    it with the correctives as BlendShapes; UsdSkel's own skinning (the blend shapes applied, then
    SkinningQuery) gives the delivered frames."""
    from pxr import Usd, UsdGeom, UsdSkel, Vt
    from solver.rig.skeletal_usd import skeletal_usd
    _, skinned, frames = clip
    result = skeletal_result(skinned, dented(skinned, frames), TOLERANCE)
    path = tmp_path / "result.usdc"
    path.write_bytes(skeletal_usd(skinned, result, 24.0))
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 24.0 and stage.GetEndTimeCode() == 23
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Result")), Usd.PrimDefaultPredicate)
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath("/Result/Skeleton"))
    assert len(skeleton.GetJointsAttr().Get()) == len(skinned.joint_names)
    mesh = stage.GetPrimAtPath("/Result/Mesh")
    skeleton_query, skinning = cache.GetSkelQuery(skeleton), cache.GetSkinningQuery(mesh)
    binding = UsdSkel.BindingAPI(mesh)
    names = list(binding.GetBlendShapesAttr().Get())
    assert len(names) == result.correctives.count
    to_world = np.array(UsdGeom.Xformable(skeleton.GetPrim()).ComputeLocalToWorldTransform(0)).T
    for k in (0, 12, 23):
        code = Usd.TimeCode(k)
        points = np.array(UsdGeom.Mesh(mesh).GetPointsAttr().Get(), np.float64)
        weights = np.array(skeleton_query.GetAnimQuery().ComputeBlendShapeWeights(code))
        for name, target in zip(names, binding.GetBlendShapeTargetsRel().GetTargets()):
            shape = UsdSkel.BlendShape(stage.GetPrimAtPath(target))
            points[np.array(shape.GetPointIndicesAttr().Get())] += (
                weights[names.index(name)] * np.array(shape.GetOffsetsAttr().Get()))
        skinned_points = Vt.Vec3fArray.FromNumpy(points.astype(np.float32))
        assert skinning.ComputeSkinnedPoints(skeleton_query.ComputeSkinningTransforms(code), skinned_points, code)
        world = np.array(skinned_points, np.float64) @ to_world[:3, :3].T + to_world[:3, 3]
        assert np.abs(world - skinned.weld.unwelded(result.frames[k])).max() < 2e-5


def test_a_sixty_fps_clip_on_the_skeleton_is_a_tenth_of_its_vertex_animation(tmp_path):
    """The studio animation thin onto big at 60 fps (58 frames onto 16,660 file vertices) through the command
    line's whole run: the skeletal GLB (the target's own file, the clip, the correctives) is at most a tenth of
    the same delivered frames as vertex animation, and still delivers them within the tolerance."""
    import cli
    out, report = tmp_path / "clip.glb", tmp_path / "report.json"
    assert cli.main(["run", "--source-animated", str(STUDIO / "character.glb"), "--target-rest",
                     str(STUDIO / "target.glb"), "--fps", "60", "--rig-out", "skeletal", "--out", str(out),
                     "--report", str(report), "--quiet"]) == 0
    frames = read_sequence(out)
    assert len(frames.frames) >= 58
    assert out.stat().st_size <= len(animated_glb(frames.frames, frames.faces, frames.fps)) / 10
    assert json.loads(report.read_text())["rig"]["delivered_max_mm"] <= 1.0 + 1e-6
