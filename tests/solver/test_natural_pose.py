"""The pose changes only where the contacts ask: the naturalness measure and the solver against it."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver.io.cases import case_options
from solver.terms.inside import find_penetrations, rest_overlaps
from solver.evaluation.metrics import evaluate_case, metric_setup, naturalness
from solver.segmentation import joints, part_geometry
from solver_cases import case, inputs, solved


def _report(name, vertices, **overrides):
    options = case_options(case(name), **overrides)
    return evaluate_case(case(name), vertices, options, metric_setup(inputs(name), options))


def test_a_turned_free_forearm_shows_off_chain():
    """On hand-on-belly the right arm touches nothing: turning its forearm by 10° about the elbow shows as a
    10° off-chain turn of forearm and hand, and nowhere else; the palm's chain does not count."""
    name = "hand_on_belly"
    c, inp = case(name), inputs(name)
    naive = c.meshes["target_pose_naive"]
    setup = metric_setup(inp, case_options(c))
    seg = inp.segmentation
    elbow = joints(naive, seg, part_geometry(inp.faces, seg, naive))[seg.parts.index("forearm_r")]
    moved = np.isin(seg.labels, [seg.parts.index("forearm_r"), seg.parts.index("hand_r")])
    turned = naive.copy()
    turned[moved] = elbow + (naive[moved] - elbow) @ Rotation.from_rotvec([0, 0, np.radians(10)]).as_matrix().T
    assert naturalness(naive, naive, setup)["off_chain_max_deg"] < 1e-6
    nat = naturalness(turned, naive, setup)
    assert nat["off_chain_max_deg"] == pytest.approx(10.0, abs=0.01)
    assert nat["off_chain_worst_part"] in ("forearm_r", "hand_r")
    assert {"hand_l", "forearm_l", "upper_arm_l", "chest", "belly"} <= set(nat["chain"])
    assert nat["part_angles_deg"]["upper_arm_r"] < 1e-6 and nat["head_shift_mm"] < 1e-6


@pytest.mark.parametrize("name", ["hands_on_hips_big_to_thin", "arms_down_big_to_thin"])
def test_heavy_to_thin_legs_do_not_cross(name):
    """The heavy source's thighs touch, at rest (hands_on_hips_big_to_thin) or standing (arms_down_big_to_thin,
    a girth contact). Held (the paper), they pull the thin target's feet together; by default they are not
    held: the stance stays within 15 % of the naive one and nothing is inside."""
    ours = _report(name, solved(name).vertices)
    assert 0.85 <= ours["naturalness"]["stance_ratio"] <= 1.15
    assert ours["naturalness"]["off_chain_max_deg"] <= 5.0
    assert ours["penetration"]["non_adjacent"]["vertices"] == 0
    assert ours["contacts"]["pairs"] == 0 or ours["contacts"]["pairs_kept_fraction"] >= 0.9
    held = _report(name, solved(name, morphology_contacts="keep").vertices, morphology_contacts="keep")
    assert held["naturalness"]["stance_ratio"] < 0.85


@pytest.mark.parametrize("name", ["hand_on_belly", "hand_on_hip_free_arm"])
def test_the_free_arm_keeps_its_pose(name):
    """The arm that touches nothing keeps the naive turn (within 2°) while the other arm meets its contacts."""
    nat = _report(name, solved(name).vertices)["naturalness"]
    free = [p for p in ("upper_arm_r", "forearm_r", "hand_r") if p not in nat["chain"]]
    assert len(free) == 3
    assert max(nat["part_angles_deg"][p] for p in free) < 2.0
    assert nat["off_chain_max_deg"] <= 5.0 and nat["head_shift_mm"] < 20


def test_what_the_target_overlaps_at_rest_is_allowed():
    """Parts a target's own shape sinks into each other (here: a 'rest' with the hands in the hips) are not
    pushed further apart than that: as deep as at rest is not a penetration, deeper is."""
    name = "hands_on_hips_thin_to_big"
    inp = inputs(name)
    setup = metric_setup(inp, case_options(case(name)))
    rest = case(name).meshes["target_pose_naive"]
    allowed = rest_overlaps(rest, setup.geo, setup.testable, "winding")
    assert (allowed > 0).sum() > 20
    assert len(find_penetrations(rest, setup.geo, setup.testable, "winding", allowed)) == 0
    hands = np.isin(setup.labels, [setup.parts.index("hand_l"), setup.parts.index("hand_r")])
    deeper = rest.copy()
    deeper[hands, 0] -= 0.004 * np.sign(rest[hands, 0] - rest[:, 0].mean())  # each hand 4 mm further in
    pens = find_penetrations(deeper, setup.geo, setup.testable, "winding", allowed)
    assert len(pens) > 0 and np.all(pens.depth > pens.allowance)
