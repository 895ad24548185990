"""What a transfer must show on real bodies (default preset, the bundled anny cases).

The thresholds are the project's acceptance figures: penetrations of the naive
transfer gone, contacts kept, feet on the ground, the target's shape and
volumes, and on the contact-free case the body model's own pose.
"""
from pathlib import Path

import numpy as np
import pytest

from solver.io.cases import case_inputs, case_options, load_case
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.segmentation import joints, part_geometry
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import transfer
from solver.options import preset_options
from solver_cases import case, inputs, solved


def _report(name, vertices):
    c = case(name)
    options = case_options(c)
    return evaluate_case(c, vertices, options, metric_setup(inputs(name), options))


@pytest.fixture(scope="module", params=["hands_on_hips_thin_to_big", "arms_down_thin_to_big"])
def thin_to_big(request):
    name = request.param
    return name, _report(name, solved(name).vertices), _report(name, case(name).meshes["target_pose_naive"]), \
        _report(name, case(name).meshes["source_pose"])


def _inside(report):
    p = report["penetration"]
    return p["non_adjacent"]["vertices"] + p["adjacent_off_seam"]["vertices"]


def test_naive_penetrations_vanish(thin_to_big):
    _, ours, naive, _ = thin_to_big
    assert _inside(naive) > 100
    assert _inside(ours) == 0


def test_contacts_and_feet_stay(thin_to_big):
    _, ours, _, _ = thin_to_big
    if ours["contacts"]["pairs"]:  # arms down: no pair is held (the arms' one-vertex grazes are not)
        assert ours["contacts"]["pairs_kept_fraction"] >= 0.9
    assert ours["contacts"]["ground_kept_fraction"] >= 0.9
    assert ours["penetration"]["below_ground"]["vertices"] == 0


def test_target_shape_and_volume(thin_to_big):
    _, ours, _, source = thin_to_big
    assert ours["shape"]["edge_error_mean_pct"] <= 0.5 * source["shape"]["edge_error_mean_pct"]
    assert ours["shape"]["volume_error_mean_pct"] < 2.0


def test_energies_fall(thin_to_big):
    name = thin_to_big[0]
    E = solved(name).energy
    # the pose steps stretch the seams at first (arms pushed out of a bigger belly); the shape steps repair them
    assert E["shape"][-1] <= min(E["shape"][0], max(E["shape"])) * 0.75
    assert E["volume"][-1] <= E["volume"][0] / 100
    total = np.array(E["total"])
    # arms down stops calm after 15 iterations, its shoulders still relaxing (shape energy -5 % an iteration)
    assert total[-1] <= total[len(total) // 2] and total[-1] < total[0] / 5


def test_contact_free_pose_matches_the_body_model():
    report = _report("step_contact_free", solved("step_contact_free").vertices)
    assert report["pose"]["error_mean_mm"] < 20.0
    assert _inside(report) == 0


def _elbow_angles(V, name):
    """Degrees at each elbow between the upper arm (shoulder → elbow) and the forearm (elbow → wrist)."""
    seg = inputs(name).segmentation
    c = joints(V, seg, part_geometry(inputs(name).faces, seg, V))
    out = []
    for side in "lr":
        shoulder, elbow, wrist = (c[seg.parts.index(f"{p}_{side}")] for p in ("upper_arm", "forearm", "hand"))
        a, b = shoulder - elbow, wrist - elbow
        out.append(np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))))
    return np.array(out)


def test_bent_elbows_stay_bent():
    """Hands on hips bends both elbows; repulsion between forearm and upper arm must not straighten them."""
    name = "hands_on_hips_thin_to_big"
    before = _elbow_angles(case(name).meshes["source_pose"], name)
    after = _elbow_angles(solved(name).vertices, name)
    assert (before < 120).all()
    assert np.abs(after - before).max() < 10.0


@pytest.mark.parametrize("shape_term", ["arap", "laplacian"])
def test_identity_with_delta_offsets_is_exact(shape_term):
    """With the source's own rest shape as target, 'delta' offsets and volumes give back source_pose."""
    inp = inputs("hands_on_hips_thin_to_big")
    same = TransferInputs(inp.source_rest, inp.source_pose, inp.source_rest, inp.faces, inp.segmentation)
    result = transfer(same, preset_options("default", shape_term=shape_term, shape_offsets="delta",
                                           volume_targets="delta", max_iterations=15))
    assert np.abs(result.vertices - inp.source_pose).max() < 1e-6 * np.ptp(inp.source_rest[:, 1])


HELDOUT = Path(__file__).resolve().parents[2] / "bench" / "heldout"


def _heldout_report(name):
    c = load_case(HELDOUT / name)
    case_in, options = case_inputs(c), case_options(c)
    return evaluate_case(c, transfer(case_in, options).vertices, options, metric_setup(case_in, options))


def test_a_hand_stays_on_a_shoulder_of_a_taller_body():
    """A 1.42 m body's hand on its shoulder onto a 2.10 m one (held out): the first shape steps lengthen the arm
    past the shoulder; with the pairs in the global solve the hand stays on it, and the mouth's inside crossing
    the neck's cap no longer frees the head (main before: 0 of 94 pairs kept, the head turned 22.8°), and the
    elbow's swing about the held hand is held to the source's (pose_free_turns: 59 of 94 kept without it, 83)."""
    report = _heldout_report("heldout_shoulder_rub_short_to_tall")
    assert report["contacts"]["pairs_kept_fraction"] >= 0.8
    assert report["naturalness"]["off_chain_max_deg"] < 5.0
    assert _inside(report) == 0


def test_a_hand_stays_on_a_belly_grown_under_it():
    """A thin man's hand on his belly onto a heavy woman (held out): the shape steps grow the belly under the
    palm; the pairs in the global solve keep more of the hand on it (main before: 59 of 87 kept, the hand's
    volume 6 % off). The hand's volume error is not settled at the 22-iteration cap: 3.4, 3.4, 5.6 and 6.6 %
    after 16, 22, 30 and 39 (converged) iterations before the rigid pieces (anny's eyes and teeth) were kept
    to their shape in every iteration, 4.4, 5.3, 5.7 and 4.1 % since; the bar holds it below the 6 % before."""
    report = _heldout_report("heldout_hand_on_belly_thin_to_big")
    assert report["contacts"]["pairs_kept_fraction"] >= 0.75
    assert report["shape"]["volume_error_max_pct"] < 6.0
    assert _inside(report) == 0
