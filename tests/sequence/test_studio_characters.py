"""The bundled studio-like characters end to end, with the defaults and no map (examples/studio/, made by
tools/make_studio.py): a Mixamo-named, T-posed, centimetre, seam-split, armoured skinned character's animation
onto a differently shaped one of the same kind, and the reverse; measured on the frames as delivered."""
import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import cli
from service_helpers import REPO
from solver.io.meshes import read_mesh
from solver.io.sequences import npz_bytes, read_sequence
from solver.io.skinning import animated_source, read_skinned

STUDIO = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
TOUCH = 0.005  # m: a hand this close to the torso (vertex to vertex) lies on it


@pytest.fixture(scope="module", params=[("character.glb", "target.glb", None), ("target.glb", "character.glb",
                                                                                   "HandOnHip")],
                ids=["thin_to_big", "big_to_thin"])
def delivered(request, tmp_path_factory):
    """(source file, animation, target file, the result's frames, the report) of one direction."""
    source, target, animation = request.param
    out = tmp_path_factory.mktemp("studio")
    (out / "seq.json").write_text(json.dumps({"quality_every": 4}))
    args = ["run", "--source-animated", str(STUDIO / source), "--target-rest", str(STUDIO / target),
            "--sequence-options", str(out / "seq.json"), "--out", str(out / "result.glb"),
            "--report", str(out / "report.json"), "--quiet"]
    assert cli.main(args + (["--animation", animation] if animation else [])) == 0
    return (source, animation, target, read_sequence(out / "result.glb").frames,
            json.loads((out / "report.json").read_text()), out / "result.glb")


def test_the_result_is_on_the_targets_own_vertices(delivered):
    source, _, target, frames, report, _ = delivered
    V, _ = read_mesh(STUDIO / target)
    assert frames.shape == (24, len(V), 3)
    assert report["target_fit"]["seam_split"] and report["source_read"]["parts_from"] == "joint names (mixamo)"
    rig = report["rig"]  # on the target's own skeleton (rig_out auto), within the corrective tolerance
    assert rig["joints"] == 52 and rig["delivered_max_mm"] <= 1.0 + 1e-6


def test_pieces_stay_rigid_and_nothing_is_inside_anything(delivered):
    summary = delivered[4]["quality"]["summary"]
    assert summary["pieces_edge_error_max_pct"]["worst"] <= 0.5
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0  # no vertex more than 1 mm inside another part
    assert summary["below_ground_vertices"]["worst"] == 0 and summary["ground_kept_fraction"]["worst"] == 1.0


def test_the_feet_stay_and_the_motion_is_as_smooth_as_the_sources(delivered):
    temporal = delivered[4]["temporal"]
    assert temporal["foot_sliding_mm"]["max"] <= 1.0
    assert temporal["smoothness_ratio"] <= 1.2


def test_the_hand_on_the_hip_is_kept(delivered):
    source, animation, _, frames, report, _ = delivered
    held = report["quality"]["contact_frames"]  # the frames the source holds a contact in, measured as delivered
    assert held["frames"] > 0 and held["kept_on_surface"] >= 0.8
    src = animated_source((STUDIO / source).read_bytes(), source, animation=animation)
    parts, labels = src.segmentation.parts, np.asarray(src.segmentation.labels)
    hand, torso = labels == parts.index("hand_r"), np.isin(labels, [parts.index("hips"), parts.index("belly")])
    result = frames[:, src.skinned.weld.first]  # the welded template's vertices of the delivered frames

    def gap(V):
        return cKDTree(V[torso]).query(V[hand])[0].min()
    touching = [k for k in range(len(frames)) if gap(src.frames.frames[k]) < TOUCH]
    assert len(touching) >= 12  # from frame 8 on, the hand lies on the hip
    assert max(gap(result[k]) for k in touching) < TOUCH
    assert gap(result[0]) > 0.1  # and it was not there before


def test_evaluate_measures_the_delivered_frames_of_ones_own_characters(delivered, tmp_path, capsys):
    source, animation, target, frames, _, result = delivered
    out = tmp_path / "quality.json"
    args = ["evaluate", str(result), "--source-animated", str(STUDIO / source), "--target-rest", str(STUDIO / target),
            "--json", str(out)] + (["--animation", animation] if animation else [])
    assert cli.main(args) == 0
    assert "pieces_edge_error_max_pct" in capsys.readouterr().out
    quality = json.loads(out.read_text())
    assert len(quality["per_frame"]) == 24 and quality["summary"]["pieces_edge_error_max_pct"]["worst"] <= 0.5
    assert quality["summary"]["penetration_max_depth_mm"]["worst"] <= 1.0
    short = tmp_path / "short.npz"  # the result's first 10 frames: not the clip's 24
    short.write_bytes(npz_bytes(frames[:10], read_mesh(STUDIO / target)[1], 24.0))
    assert cli.main(args[:1] + [str(short)] + args[2:]) == 2
    assert "short.npz: 10 frames, animation 'HandOnHip' has 24" in capsys.readouterr().err


def test_the_service_takes_a_studio_character_and_its_animation_by_name(client, one_worker):
    """The API's ``sequence`` ``animation`` picks the clip of a file holding two (Idle, HandOnHip); a name the
    file does not hold is refused at submit, naming the field and listing the clips."""
    from sequence_helpers import FAST
    from service_helpers import wait_status
    files = {"source_animated": ("big.glb", (STUDIO / "target.glb").read_bytes()),
             "target_rest": ("thin.glb", (STUDIO / "character.glb").read_bytes())}
    sequence = {"animation": "HandOnHip", "fps": 4, "warm_max_iterations": 1, "warm_min_iterations": 1,
                "quality_every": 0}
    r = client.post("/v1/jobs", files=files, data={"options": json.dumps({**FAST, "max_iterations": 3}),
                                                   "sequence": json.dumps(sequence)})
    assert r.status_code == 202, r.text
    assert r.json()["frames"] == 4  # HandOnHip at 4 fps, not Idle's two keys
    read = r.json()["source_read"]
    assert read["animation"] == "HandOnHip" and read["animations"] == ["Idle", "HandOnHip"] and not read["warnings"]
    still = client.post("/v1/jobs", files=files, data={"options": json.dumps({**FAST, "max_iterations": 1}),
                                                       "sequence": json.dumps({"quality_every": 0})})
    assert still.status_code == 202 and "'Idle' barely moves" in still.json()["source_read"]["warnings"][0]
    client.delete(f"/v1/jobs/{still.json()['id']}")  # a cancel: only its status was to see
    done = wait_status(client, r.json()["id"], ("finished", "failed"), timeout=180)
    assert done["status"] == "finished", done
    result = client.get(done["links"]["result_glb"])  # on the thin character's own skeleton (rig_out auto)
    assert [a["name"] for a in json.loads(result.content[20:20 + int.from_bytes(result.content[12:16], "little")])
            ["animations"]] == ["retargeted"]
    frames = read_sequence(result.content, "result.glb").frames
    assert frames.shape == (4, len(read_mesh(STUDIO / "character.glb")[0]), 3)
    vertex = read_sequence(client.get(done["links"]["result_glb"] + "?rig=vertex").content, "vertex.glb").frames
    assert np.abs(vertex - frames).max() < 1e-4  # the same delivered frames, as morph targets (the page's)
    rig = done["quality"]["rig"]
    assert rig["joints"] == 52 and rig["delivered_max_mm"] <= 1.0 + 1e-6 and rig["skeletal_max_mm"] > 1.0
    r = client.post("/v1/jobs", data={"example": "walk_thin_to_big", "sequence": json.dumps({"rig_out": "skeletal"})})
    assert r.status_code == 422 and r.json()["detail"]["field"] == "sequence.rig_out"  # no target file to rig
    # a bare target: the skinned source's skeleton carried onto it (solver.rig.carried_rig)
    plain_glb = trimesh.Trimesh(*read_mesh(STUDIO / "character.glb"), process=False).export(file_type="glb")
    plain = {**files, "target_rest": ("plain.glb", plain_glb)}
    r = client.post("/v1/jobs", files=plain, data={"options": json.dumps({**FAST, "max_iterations": 3}),
                                                   "sequence": json.dumps({**sequence, "rig_out": "skeletal"})})
    assert r.status_code == 202, r.text
    done = wait_status(client, r.json()["id"], ("finished", "failed"), timeout=180)
    assert done["status"] == "finished", done
    rigged = read_skinned(client.get(done["links"]["result_glb"]).content, "result.glb")
    assert len(rigged.joint_names) == 52 and rigged.joint_names[0] == "mixamorig:Hips"
    assert np.abs(rigged.weld.unwelded(rigged.rest) - read_mesh(STUDIO / "character.glb")[0]).max() < 1e-5
    r = client.post("/v1/jobs", files=files, data={"sequence": json.dumps({"animation": "Run"})})
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail["field"] == "source_animated" and "'Idle', 'HandOnHip'" in detail["reason"]


def test_an_a_posed_walk_onto_the_t_posed_armoured_character(tmp_path):
    """anny's A-posed skinned walk (examples/skinned) onto the big studio character: another mesh (seams,
    armour), another rest pose (T), another skeleton. The target is turned to the source's rest pose and fitted
    (solver.registration.unpose); its armour, which the source's template does not have, comes back rigid."""
    from solver.terms.pieces import mesh_pieces
    walk = REPO / "examples" / "skinned" / "walk_thin_to_big" / "character.glb"
    out, report = tmp_path / "walk.glb", tmp_path / "report.json"
    assert cli.main(["run", "--source-animated", str(walk), "--target-rest", str(STUDIO / "target.glb"),
                     "--fps", "5", "--out", str(out), "--report", str(report), "--quiet"]) == 0
    rep = json.loads(report.read_text())
    fit = rep["target_fit"]
    assert fit["rest_pose_turned"]["deg"] > 15 and fit["largest_turn_deg"] < 15
    assert fit["fraction_beyond_threshold"] <= 0.01
    summary = rep["quality"]["summary"]
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0 and summary["below_ground_vertices"]["worst"] == 0
    V0, F = read_mesh(STUDIO / "target.glb")
    frames = read_sequence(out).frames
    assert frames.shape == (6, len(V0), 3)
    body = json.loads((STUDIO / "case.json").read_text())["body_vertices"]["file"]  # the Armor mesh comes after
    pieces = [p for p in mesh_pieces(V0, F) if p.min() >= body]  # the six armour shells
    assert len(pieces) == 6
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    for p in pieces:
        e = edges[np.isin(edges[:, 0], p)]
        rest = np.linalg.norm(V0[e[:, 0]] - V0[e[:, 1]], axis=1)
        for V in frames:
            assert np.abs(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1) / rest - 1).mean() < 0.005


def test_a_soldier_of_many_plates_walks_without_diverging_and_its_plates_stay_rigid(tmp_path):
    """examples/studio/soldier_walk: every shell cut into plates (36, each on its own bone), walking: what
    diverged on a downloaded armoured soldier (an overflow in the springs, then no eigenvalues in the prior)."""
    soldier = REPO / "examples" / "studio" / "soldier_walk"
    out, report = tmp_path / "walk.glb", tmp_path / "report.json"
    assert cli.main(["run", "--source-animated", str(soldier / "soldier.glb"), "--target-rest",
                     str(soldier / "soldier_big.glb"), "--fps", "10", "--out", str(out), "--report", str(report),
                     "--quiet"]) == 0
    rep = json.loads(report.read_text())
    assert rep["source_read"]["pieces"] >= 36 + 4  # the plates, anny's eyes and teeth, the skin
    summary = rep["quality"]["summary"]
    assert summary["pieces_edge_error_max_pct"]["worst"] <= 0.5
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0 and summary["below_ground_vertices"]["worst"] == 0
    assert summary["ground_kept_fraction"]["worst"] == 1.0
    assert rep["temporal"]["foot_sliding_mm"]["max"] <= 1.0 and rep["temporal"]["smoothness_ratio"] <= 1.2
    assert np.isfinite(read_sequence(out).frames).all()
