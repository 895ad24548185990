"""A character made only of rigid pieces (examples/studio/robot_of_shells, made by tools/make_robot.py: 17 closed
shells, cut back at every joint its animation turns, with a ball joint between, each piece bound whole to its
Mixamo bone, no skin) through the command line's whole run: as the source onto the studio's human, and as the
target of the human's animation. It could be neither: every shell took the part of the largest shell (its head)
and the parts, touching nowhere, had no tree (``part 'belly' does not touch its parent 'hips'``).

Both directions need the fit loosened (FIT): the robot has no surface in the gaps at its joints, where the
human has skin, so 2.8-3.9 % of either is farther than the default 1 % of the height from the other's fitted
template; as the source its shortened shins also turn 19 degrees in the fit (over fit_max_turn_deg 15)."""
import json

import igl
import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import cli
from service_helpers import REPO
from solver.io.meshes import read_mesh
from solver.io.sequences import read_sequence
from solver.io.weld import weld_seams
from solver.mesh import vertex_adjacency

ROBOT = REPO / "examples" / "studio" / "robot_of_shells" / "robot.glb"
HUMAN = REPO / "examples" / "studio" / "hand_on_hip_knee_bend" / "target.glb"
TOGETHER = 0.005  # m: how much farther from its neighbour than at rest a shell may come
FIT = ("--fit-tolerance", "0.05")
RIGID = 0.5  # %: the most a shell's mean edge error may be on the result
CASE = json.loads((ROBOT.parent / "case.json").read_text())


def run(tmp_path, source, target, *extra):
    """(exit status, the delivered frames, the report) of a 4-frame run of ``source`` onto ``target``."""
    out, report = tmp_path / "result.glb", tmp_path / "report.json"
    code = cli.main(["run", "--source-animated", str(source), "--target-rest", str(target), "--fps", "4",
                     "--out", str(out), "--report", str(report), "--quiet", *FIT, *extra])
    return code, read_sequence(out).frames, json.loads(report.read_text())


def shells(V, F):
    """The robot's shells: (file vertex -> shell (n,)), its seams (hard edges at the cuts) welded."""
    weld = weld_seams(V, F)
    _, comp = connected_components(vertex_adjacency(weld.faces, len(weld.first)), directed=False)
    return comp[weld.of]


@pytest.fixture(scope="module")
def onto_robot(tmp_path_factory):
    return run(tmp_path_factory.mktemp("onto_robot"), HUMAN, ROBOT, "--animation", "HandOnHip")


def test_the_robot_is_read_as_its_shells_each_a_part(tmp_path):
    from solver.io.skinning import animated_source
    src = animated_source(ROBOT.read_bytes(), ROBOT.name)
    parts, labels = src.segmentation.parts, np.asarray(src.segmentation.labels)
    piece = shells(src.skinned.rest, src.skinned.faces)
    assert len(parts) == 17 and len(np.unique(piece)) == 17 + len(CASE["ball_joints"])
    assert all(len(np.unique(labels[piece == s])) == 1 for s in np.unique(piece))  # a piece is in one part
    assert len({labels[piece == s][0] for s in range(17)}) == 17  # and each shell in its own
    assert parts[src.segmentation.parent[parts.index("shin_l")]] == "thigh_l"  # the tree from the joints'


def test_the_robots_own_animation_has_no_piece_inside_another():
    """The source's motion itself is clean: no vertex of a piece inside another in any frame (its rigid shells
    would collide at knees, hips, elbows, wrists, ankles and shoulders if they were not cut back there)."""
    from solver.io.skinning import animated_source
    src = animated_source(ROBOT.read_bytes(), ROBOT.name, fps=8)
    _, piece = connected_components(vertex_adjacency(src.faces, len(src.rest)), directed=False)
    for V in [src.rest, *src.frames.frames]:
        for s in np.unique(piece):
            faces = src.faces[piece[src.faces[:, 0]] == s]
            assert (np.abs(igl.fast_winding_number(V, faces, V[piece != s])) < 0.5).all()


def test_the_robot_as_the_source(tmp_path):
    (tmp_path / "options.json").write_text(json.dumps({"fit_max_turn_deg": 25}))  # its shortened shins turn 19
    code, frames, report = run(tmp_path, ROBOT, HUMAN, "--options", str(tmp_path / "options.json"))
    assert code == 0
    assert frames.shape == (4, len(read_mesh(HUMAN)[0]), 3) and np.isfinite(frames).all()
    assert report["source_read"]["pieces"] == 17 + len(CASE["ball_joints"])
    assert report["source_read"]["parts_from"] == "joint names (mixamo)"


def test_the_robot_as_the_target_is_delivered_on_its_own_vertices_on_the_ground(onto_robot):
    code, frames, report = onto_robot
    assert code == 0
    assert frames.shape == (4, len(read_mesh(ROBOT)[0]), 3) and np.isfinite(frames).all()
    summary = report["quality"]["summary"]
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0
    assert summary["below_ground_vertices"]["worst"] == 0 and summary["ground_kept_fraction"]["worst"] == 1.0


def test_the_robots_shells_are_kept_rigid(onto_robot):
    """Every one of the 17 shells and the ball joints keeps its shape on the robot as the target (the largest
    shell, its head, was taken for a skin and bent with the result; skinned back onto the robot's skeleton, an
    ankle's ball was bent 1.45 % by corrections blended between two frames)."""
    _, frames, _ = onto_robot
    V0, F = read_mesh(ROBOT)
    piece = shells(V0, F)
    E = igl.edges(F)
    rest = np.linalg.norm(V0[E[:, 0]] - V0[E[:, 1]], axis=1)
    for s in range(piece.max() + 1):
        e = E[piece[E[:, 0]] == s]
        r = rest[piece[E[:, 0]] == s]
        for V in frames:
            assert np.abs(np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1) / r - 1).mean() * 100 <= RIGID


def test_the_robots_shells_stay_together(onto_robot):
    """Each piece stays within TOGETHER of the piece nearest it at rest, beyond how far the two come apart in
    the robot's own animation of the same motion (a shell's end sweeps round its ball joint as the joint turns).
    Each placed on its own at the best fit to the points carried from the template, a ball joint in a gap (the
    hips' and the elbow's, carried from the skin stretched over them up to 48 mm away) went 9.9 mm off its
    shell; held together (solver.terms.pieces.place_together) none goes 0.5 mm."""
    from solver.io.skinning import animated_source
    _, frames, _ = onto_robot
    V0, F = read_mesh(ROBOT)
    piece = shells(V0, F)
    ids = np.unique(piece)
    assert len(ids) == 17 + len(CASE["ball_joints"])

    def gaps(V):
        trees = [cKDTree(V[piece == s]) for s in ids]
        return np.array([[trees[a].query(V[piece == b])[0].min() if a != b else np.inf for b in ids] for a in ids])
    at_rest = gaps(V0)
    neighbours = at_rest == at_rest.min(axis=1, keepdims=True)  # each piece and the one nearest it at rest
    own = animated_source(ROBOT.read_bytes(), ROBOT.name, fps=4)
    apart = np.max([gaps(own.skinned.weld.unwelded(V)) for V in own.frames.frames], axis=0)
    for V in frames:
        assert (gaps(V)[neighbours] - apart[neighbours]).max() <= TOGETHER
