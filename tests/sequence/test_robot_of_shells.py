"""A character made only of rigid shells (examples/studio/robot_of_shells, made by tools/make_robot.py: 17 closed
shells, each bound whole to its Mixamo bone, 2 mm apart at the joints, no skin) through the command line's whole
run with the defaults: as the source onto the studio's human, and as the target of the human's animation. It
could be neither: every shell took the part of the largest shell (its head) and the parts, touching nowhere,
had no tree (``part 'belly' does not touch its parent 'hips'``)."""
import json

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


def run(tmp_path, source, target, *extra):
    """(exit status, the delivered frames, the report) of a 4-frame run of ``source`` onto ``target``."""
    out, report = tmp_path / "result.glb", tmp_path / "report.json"
    code = cli.main(["run", "--source-animated", str(source), "--target-rest", str(target), "--fps", "4",
                     "--out", str(out), "--report", str(report), "--quiet", *extra])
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
    assert len(parts) == 17 and len(np.unique(piece)) == 17
    assert all(len(np.unique(labels[piece == s])) == 1 for s in np.unique(piece))  # a shell is one part
    assert len({labels[piece == s][0] for s in np.unique(piece)}) == 17  # and each its own
    assert parts[src.segmentation.parent[parts.index("shin_l")]] == "thigh_l"  # the tree from the joints'


def test_the_robot_as_the_source(tmp_path):
    code, frames, report = run(tmp_path, ROBOT, HUMAN)
    assert code == 0
    assert frames.shape == (4, len(read_mesh(HUMAN)[0]), 3) and np.isfinite(frames).all()
    assert report["source_read"]["pieces"] == 17 and report["source_read"]["parts_from"] == "joint names (mixamo)"


def test_the_robot_as_the_target_is_delivered_on_its_own_vertices_on_the_ground(onto_robot):
    code, frames, report = onto_robot
    assert code == 0
    assert frames.shape == (4, len(read_mesh(ROBOT)[0]), 3) and np.isfinite(frames).all()
    summary = report["quality"]["summary"]
    assert summary["penetration_max_depth_mm"]["worst"] <= 1.0
    assert summary["below_ground_vertices"]["worst"] == 0 and summary["ground_kept_fraction"]["worst"] == 1.0


def test_the_robots_shells_stay_together(onto_robot):
    _, frames, _ = onto_robot
    V0, F = read_mesh(ROBOT)
    piece = shells(V0, F)
    ids = np.unique(piece)

    def gaps(V):
        trees = [cKDTree(V[piece == s]) for s in ids]
        return np.array([[trees[a].query(V[piece == b])[0].min() if a != b else np.inf for b in ids] for a in ids])
    at_rest = gaps(V0)
    neighbours = at_rest < 0.01  # shells that meet at a joint
    assert neighbours.sum() >= 2 * 16  # a tree of 17 shells
    for V in frames:
        assert (gaps(V)[neighbours] - at_rest[neighbours]).max() <= TOGETHER
