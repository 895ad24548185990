"""`shape-transfer contacts` lists a pose's contact groups before any solve; `run --from-result` re-solves warm."""
import json

import numpy as np

from solver.solve.transfer import list_contact_groups
from solver.io.cases import case_options
from solver.io.meshes import write_mesh
from solver_cases import EXAMPLES, case, inputs, run

CASE = "hand_on_belly"
GROUPS = ["belly~forearm_l:0", "belly~hand_l:0", "foot_l~ground:0", "foot_r~ground:0"]


def test_contacts_lists_the_groups_of_a_bundled_case(tmp_path):
    done = run("contacts", "--case", EXAMPLES / CASE, "--json", tmp_path / "groups.json")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split()[0] for line in lines] == GROUPS
    assert lines[1].split()[1:3] == ["pose", "held"]
    # each line's count is its group's, found on the case's own meshes: distinct vertices of the pair's parts
    found = list_contact_groups(inputs(CASE), case_options(case(CASE)), vertex_ids=True)
    assert [line.split()[line.split().index("vertices") - 1] for line in lines] == [str(g["vertices"]) for g in found]
    labels, parts = inputs(CASE).segmentation.labels, inputs(CASE).segmentation.parts
    hand = found[1]["vertex_ids"]
    assert len(hand) == found[1]["vertices"] > 0 and {parts[p] for p in labels[hand]} == {"belly", "hand_l"}
    groups = json.loads((tmp_path / "groups.json").read_text())
    assert [g["id"] for g in groups] == GROUPS and groups[1]["parts"] == ["belly", "hand_l"]
    assert 1.0 < groups[1]["centroid"][1] < 1.3  # the hand on the belly, metres above the ground


def test_contacts_of_files_without_a_target_and_an_unknown_group_exits_2(tmp_path):
    c = case(CASE)
    write_mesh(tmp_path / "rest.ply", c.meshes["source_rest"], c.faces)
    write_mesh(tmp_path / "pose.obj", c.meshes["source_pose"], c.faces)
    (tmp_path / "seg.json").write_text(json.dumps(c.segmentation))
    (tmp_path / "options.json").write_text(json.dumps({"contacts": {"drop": ["belly~forarm_l"]}}))
    files = ["--source-rest", tmp_path / "rest.ply", "--source-pose", tmp_path / "pose.obj",
             "--segmentation", tmp_path / "seg.json"]
    done = run("contacts", *files, "--options", tmp_path / "options.json")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert done.stderr.startswith("shape-transfer: error: options.contacts.drop: no contact group or part pair "
                                  "'belly~forarm_l'"), done.stderr
    (tmp_path / "options.json").write_text(json.dumps({"contacts": {"drop": ["belly~forearm_l"]}}))
    done = run("contacts", *files, "--options", tmp_path / "options.json")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[0].split()[:4] == ["belly~forearm_l:0", "pose", "not", "held"]


def test_contacts_with_the_target_tells_a_girth_contact(tmp_path):
    """arms_down_big_to_thin's standing thighs: a pose contact from the source's files alone, a morphology
    (girth) one, not held, once --target-rest gives the thin target."""
    c = case("arms_down_big_to_thin")
    for name in ("source_rest", "source_pose", "target_rest"):
        write_mesh(tmp_path / f"{name}.ply", c.meshes[name], c.faces)
    (tmp_path / "seg.json").write_text(json.dumps(c.segmentation))
    files = ["--source-rest", tmp_path / "source_rest.ply", "--source-pose", tmp_path / "source_pose.ply",
             "--segmentation", tmp_path / "seg.json"]
    for extra, kind_held in (([], ["pose", "held"]), (["--target-rest", tmp_path / "target_rest.ply"],
                                                      ["morphology", "not", "held"])):
        done = run("contacts", *files, *extra)
        assert done.returncode == 0, done.stderr
        thighs = [line.split() for line in done.stdout.splitlines() if line.startswith("thigh_l~thigh_r:0")]
        assert thighs and thighs[0][1:1 + len(kind_held)] == kind_held


def test_run_from_result_re_solves_with_a_group_dropped(tmp_path):
    c = case(CASE)
    earlier = tmp_path / "earlier.glb"  # any mesh of the template stands for an earlier result here
    write_mesh(earlier, c.meshes["target_pose_naive"], c.faces)
    # a warm start runs under the re-solve cap
    (tmp_path / "drop.json").write_text(json.dumps({"contacts": {"drop": ["belly~forearm_l"]},
                                                    "restart_max_iterations": 1, "restart_min_iterations": 1}))
    done = run("run", "--case", EXAMPLES / CASE, "--from-result", earlier, "--options", tmp_path / "drop.json",
               "--out", tmp_path / "r.ply", "--report", tmp_path / "report.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["from_result"] == str(earlier) and report["iterations"] == 1
    held = {g["id"]: g["held"] for g in report["contact_groups"]}
    assert held == {**dict.fromkeys(GROUPS, True), "belly~forearm_l:0": False}
    assert all(0.0 <= g["kept_fraction"] <= 1.0 for g in report["contact_groups"])


def test_run_from_result_is_checked(tmp_path):
    tetra = tmp_path / "tetra.ply"
    write_mesh(tetra, np.eye(4, 3), np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]))
    done = run("run", "--case", EXAMPLES / CASE, "--from-result", tetra, "--out", tmp_path / "r.ply")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    n = len(case(CASE).meshes["source_pose"])
    assert f"{tetra}: 4 vertices, source_pose has {n}" in done.stderr, done.stderr
    done = run("run", "--case", EXAMPLES / "sequences" / "walk_thin_to_big", "--from-result", tetra,
               "--out", tmp_path / "s.glb")
    assert done.returncode == 2 and "--from-result: re-solves one pose, not a sequence" in done.stderr, done.stderr
    assert not (tmp_path / "r.ply").exists()


def test_submit_from_job_takes_no_other_inputs(tmp_path):
    done = run("submit", "--from-job", "20000101T000000-0000000000", "--example", CASE, "--url", "http://127.0.0.1:9")
    assert done.returncode == 2  # refused before anything is sent
    assert done.stderr == "shape-transfer: error: --from-job: reuses that job's inputs: give no --example with it\n"
