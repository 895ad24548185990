"""Characters as exporters write them (solver/io/gltf_scene.py, weld.py, joint_names.py, skinning.py): seams
welded, every mesh of a skin read under its node scale, unused meshes ignored, several characters or animations
chosen by name, joint names of the field's skeletons mapped to parts, a still animation warned about; and rigid
pieces placed exactly (solver/terms/pieces.py). On the bundled studio-like character (tools/make_studio.py)."""
import copy
import json

import numpy as np
import pygltflib
import pytest
import trimesh
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

from service_helpers import REPO
from solver.errors import InputError
from solver.terms.pieces import place_rigidly, rigid_pieces
from solver.io.joint_names import recognised_joint_parts, scheme_part
from solver.io.meshes import read_mesh, read_trimesh
from solver.io.skin_segmentation import weight_segmentation
from solver.io.skinning import animated_source, read_animated_source
from solver.io.weld import weld_seams
from solver.mesh import vertex_adjacency

STUDIO = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
CHARACTER, TARGET = STUDIO / "character.glb", STUDIO / "target.glb"
ANNY = REPO / "examples" / "skinned" / "walk_thin_to_big"
BUNDLED_PARTS = set(json.loads((ANNY / "segmentation.json").read_text())["parts"])


def edited(path, change) -> bytes:
    gltf = pygltflib.GLTF2.load_from_bytes(path.read_bytes())
    change(gltf)
    return b"".join(gltf.save_to_bytes())


def test_seams_weld_back_to_the_mesh_and_split_again():
    box = trimesh.creation.box()
    V, F = box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3)  # every face its own corners
    weld = weld_seams(V * 100.0, F)  # any units: the tolerance is relative to the size
    assert len(weld.first) == 8 and weld.seams == 28 and len(weld.faces) == 12
    assert np.array_equal(weld.unwelded(weld.welded(V)), V)
    assert trimesh.Trimesh(weld.welded(V), weld.faces).is_watertight
    alone = weld_seams(box.vertices, box.faces)  # nothing to weld: the same mesh, the same order
    assert np.array_equal(alone.of, np.arange(8)) and np.array_equal(alone.faces, box.faces)


def test_the_studio_character_is_read_as_a_mixamo_download_is_meant():
    skinned, seq, read = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name)
    assert read["meshes"] == ["Body", "Armor"] and read["animation"] == "HandOnHip" and read["frames"] == 24
    assert read["file_vertices"] == len(skinned.weld.of) and read["seam_copies_welded"] > 1000
    # centimetres under the Armature's 0.01: metres, soles on the ground, about 1.86 m tall
    assert abs(np.ptp(skinned.rest[:, 1]) - 1.859) < 0.01 and abs(skinned.rest[:, 1].min()) < 1e-4
    # the file's body falls apart along its UV islands; welded, it is one surface with the armour's shells on it
    file_islands = connected_components(vertex_adjacency(skinned.weld.file_faces, len(skinned.weld.of)))[0]
    assert file_islands >= 17 + 6 and read["pieces"] == 10  # the body, anny's eyes and teeth, six armour pieces
    source = animated_source(CHARACTER.read_bytes(), CHARACTER.name)
    assert source.read["parts_from"] == "joint names (mixamo)"
    assert set(source.segmentation.parts) == BUNDLED_PARTS


def test_a_skinned_target_is_read_in_its_bind_pose_on_the_files_own_vertices():
    V, F = read_mesh(TARGET)
    skinned = read_animated_source(TARGET.read_bytes(), TARGET.name, animation="HandOnHip")[0]
    assert len(V) == len(skinned.weld.of) and np.array_equal(F, skinned.weld.file_faces)
    assert np.abs(V - skinned.weld.unwelded(skinned.rest)).max() < 1e-9
    assert 1.6 < np.ptp(V[:, 1]) < 1.75  # metres, not centimetres


def test_a_still_animation_warns_and_another_is_chosen_by_name():
    _, seq, read = read_animated_source(TARGET.read_bytes(), TARGET.name)
    assert read["animations"] == ["Idle", "HandOnHip"] and read["animation"] == "Idle" and len(seq.frames) == 2
    assert len(read["warnings"]) == 1 and "'Idle' barely moves" in read["warnings"][0]
    _, _, chosen = read_animated_source(TARGET.read_bytes(), TARGET.name, animation="HandOnHip")
    assert chosen["warnings"] == [] and chosen["frames"] == 24
    assert read_animated_source(TARGET.read_bytes(), TARGET.name, animation="1")[2]["animation"] == "HandOnHip"
    with pytest.raises(InputError, match=r"--animation 'Run' is not one of its 2 animations: 'Idle', 'HandOnHip'"):
        read_animated_source(TARGET.read_bytes(), TARGET.name, animation="Run")


def two_characters(g):
    """A second skin (the same joints) drawing the Armor mesh: two characters in one file."""
    g.skins.append(copy.deepcopy(g.skins[0]))
    g.skins[1].name = "Robot"
    armor = next(n for n in g.nodes if n.name == "Armor")
    armor.skin = 1


def test_a_file_with_two_characters_lists_them_and_mesh_chooses():
    data = edited(CHARACTER, two_characters)
    with pytest.raises(InputError, match=r"holds 2 characters: 'Armature' \(1 mesh: Body\); 'Robot' \(1 mesh: Armor\); "
                                         r"choose one with --mesh NAME") as info:
        read_animated_source(data, "two.glb")
    assert info.value.source == "two.glb"
    body = read_animated_source(data, "two.glb", mesh="Body")[2]
    assert body["meshes"] == ["Body"] and body["character"] == "Armature"
    with pytest.raises(InputError, match="--mesh 'Cape' names no character"):
        read_animated_source(data, "two.glb", mesh="Cape")


def unused_mesh(g):
    """A mesh no node draws, and a node drawing it outside the scene: what exporters leave behind."""
    g.meshes.append(copy.deepcopy(g.meshes[1]))
    g.meshes[-1].name = "Leftover"
    g.nodes.append(pygltflib.Node(name="Hidden", mesh=len(g.meshes) - 1))


def test_meshes_no_node_of_the_scene_draws_are_ignored():
    plain = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name)[2]
    read = read_animated_source(edited(CHARACTER, unused_mesh), "leftover.glb")[2]
    assert read["meshes"] == ["Body", "Armor"] and read["vertices"] == plain["vertices"]
    assert len(read_mesh(edited(CHARACTER, unused_mesh), "leftover.glb")[0]) == plain["file_vertices"]


def test_an_unskinned_scene_is_read_under_its_node_transforms():
    V, F = read_mesh(ANNY / "target_rest.glb")

    def scaled(g):  # the same mesh in centimetres under a node scaled 0.01, drawn twice, moved 1 m apart
        g.nodes = [pygltflib.Node(name="root", scale=[0.01] * 3, children=[1, 2]),
                   pygltflib.Node(name="a", mesh=0), pygltflib.Node(name="b", mesh=0, translation=[100.0, 0, 0])]
        g.scenes = [pygltflib.Scene(nodes=[0])]
        blob = bytearray(g.binary_blob())
        acc = g.accessors[g.meshes[0].primitives[0].attributes.POSITION]
        view = g.bufferViews[acc.bufferView]
        start = view.byteOffset or 0
        cm = (np.frombuffer(bytes(blob[start:start + view.byteLength]), np.float32) * 100).astype(np.float32)
        blob[start:start + view.byteLength] = cm.tobytes()
        acc.min, acc.max = [x * 100 for x in acc.min], [x * 100 for x in acc.max]
        g.set_binary_blob(bytes(blob))
    W, G = read_mesh(edited(ANNY / "target_rest.glb", scaled), "scaled.glb")
    assert len(W) == 2 * len(V) and np.array_equal(G[:len(F)], F) and np.array_equal(G[len(F):], F + len(V))
    assert np.abs(W[:len(V)] - V).max() < 1e-5 and np.abs(W[len(V):] - V - [1.0, 0, 0]).max() < 1e-5
    assert read_trimesh(edited(ANNY / "target_rest.glb", scaled), "scaled.glb").vertices.shape == W.shape


@pytest.mark.parametrize("scheme, names, expected", [
    ("mixamo", ["mixamorig:Hips", "mixamorig:Spine1", "mixamorig:LeftForeArm", "mixamorig:RightUpLeg",
                "mixamorig:LeftFoot"], ["hips", "chest", "forearm_l", "thigh_r", "foot_l"]),
    ("unreal", ["pelvis", "spine_01", "upperarm_r", "calf_l", "clavicle_l"],
     ["hips", "belly", "upper_arm_r", "shin_l", "chest"]),
    ("rigify", ["DEF-spine", "DEF-spine.003", "DEF-upper_arm.L.001", "DEF-shin.R", "DEF-f_index.01.L"],
     ["hips", "chest", "upper_arm_l", "shin_r", "hand_l"]),
    ("smpl", ["pelvis", "left_hip", "right_knee", "left_elbow", "m_avg_R_Wrist"],
     ["hips", "thigh_l", "shin_r", "forearm_l", "hand_r"]),
    ("character_creator", ["CC_Base_Hip", "CC_Base_Waist", "CC_Base_L_Upperarm", "CC_Base_R_Calf", "CC_Base_Head"],
     ["hips", "belly", "upper_arm_l", "shin_r", "head"]),
    ("anny", ["spine05", "spine02", "upperarm01.R", "lowerleg01.L", "wrist.L"],
     ["hips", "chest", "upper_arm_r", "shin_l", "hand_l"]),
])
def test_the_fields_joint_names_map_to_parts(scheme, names, expected):
    assert [scheme_part(scheme, n) for n in names] == expected
    assert scheme_part(scheme, "Tail_03") is None


def test_a_skeleton_is_recognised_only_with_its_limbs():
    mixamo = [f"mixamorig:{n}" for n in ("Hips", "Spine", "LeftUpLeg", "RightUpLeg", "LeftArm", "RightArm")]
    assert recognised_joint_parts(mixamo)[0] == "mixamo"
    assert recognised_joint_parts(mixamo[:-1]) is None  # no right arm: not a skeleton this scheme knows
    assert recognised_joint_parts(["bone001", "bone002"]) is None


def test_a_part_the_weights_leave_empty_is_folded_in_even_the_roots():
    skinned = read_animated_source((ANNY / "character.glb").read_bytes(), "character.glb")[0]
    mapping = json.loads((ANNY / "joint_parts.json").read_text())
    seg = weight_segmentation(skinned, {**mapping, "root": "ghost"})  # anny's root joint weights no vertex
    assert "ghost" not in seg["parts"] and seg["root"] == "hips" and set(seg["parts"]) == BUNDLED_PARTS


def test_rigid_pieces_are_placed_at_their_best_fit_exactly():
    box = trimesh.creation.box()
    skin = trimesh.creation.icosphere(2, radius=3.0)
    V = np.concatenate([skin.vertices, box.vertices])
    F = np.concatenate([skin.faces, box.faces + len(skin.vertices)])
    pieces = rigid_pieces(F, len(V))
    assert len(pieces) == 1 and np.array_equal(pieces[0], np.arange(len(skin.vertices), len(V)))
    turn = Rotation.from_rotvec([0.3, -0.2, 0.5])
    moved = V.copy()
    moved[pieces[0]] = turn.apply(box.vertices) + [1.0, 2.0, 3.0]
    bent = moved + np.random.default_rng(0).normal(0, 0.01, moved.shape)  # what the iteration leaves
    placed = place_rigidly(bent, V, pieces)
    assert np.abs(placed[pieces[0]] - moved[pieces[0]]).max() < 0.02
    lengths = np.linalg.norm(placed[box.edges[:, 0] + len(skin.vertices)] - placed[box.edges[:, 1] +
                                                                                    len(skin.vertices)], axis=1)
    assert np.allclose(lengths, np.linalg.norm(box.vertices[box.edges[:, 0]] - box.vertices[box.edges[:, 1]], axis=1))
    assert np.array_equal(placed[:len(skin.vertices)], bent[:len(skin.vertices)])  # the skin is not a piece


def test_segment_writes_the_files_vertices_labels_and_they_go_back_in(tmp_path, capsys):
    import cli
    out = tmp_path / "seg.json"
    assert cli.main(["segment", "--source-animated", str(CHARACTER), "--out", str(out)]) == 0
    assert "17 parts from joint names (mixamo)" in capsys.readouterr().out
    seg = json.loads(out.read_text())
    derived = animated_source(CHARACTER.read_bytes(), CHARACTER.name)
    assert len(seg["labels"]) == derived.read["file_vertices"]
    given = animated_source(CHARACTER.read_bytes(), CHARACTER.name, segmentation=out.read_bytes())
    assert np.array_equal(given.segmentation.labels, derived.segmentation.labels)
    assert given.read["parts_from"] == "segmentation"


def test_export_frame_writes_one_frame_on_the_files_vertices(tmp_path, capsys):
    import cli
    out = tmp_path / "frame12.ply"
    assert cli.main(["export-frame", "--source-animated", str(CHARACTER), "--frame", "12", "--out", str(out)]) == 0
    V, F = read_mesh(out)
    skinned, seq, _ = read_animated_source(CHARACTER.read_bytes(), CHARACTER.name)
    assert np.array_equal(F, skinned.weld.file_faces)
    assert np.abs(V - skinned.weld.unwelded(seq.frames[12])).max() < 1e-5
    assert cli.main(["export-frame", "--source-animated", str(CHARACTER), "--frame", "24", "--out", str(out)]) == 2
    assert "--frame: 24 is not a frame of animation 'HandOnHip' (0 to 23)" in capsys.readouterr().err


@pytest.mark.parametrize("path, clips", [(CHARACTER, 1), (TARGET, 2),
                                         (REPO / "examples" / "studio" / "soldier_walk" / "soldier.glb", 1)])
def test_the_studio_characters_pass_the_gltf_validator(path, clips):
    from service_helpers import gltf_report
    report = gltf_report(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    assert report["info"]["hasSkins"] and report["info"]["animationCount"] == clips
    # what a Mixamo export also has: the skinned meshes' nodes under the Armature (their transforms ignored)
    assert {m["code"] for m in report["issues"]["messages"]} <= {"NODE_SKINNED_MESH_NON_ROOT", "UNUSED_OBJECT"}
