"""The rigid pose step: exact analytic Jacobian, and contact energy going down."""
import numpy as np
import pytest

from solver.contact import (ContactWeights, SourceContacts, checked_pairs, contact_residuals, record_contacts,
                            seam_free_pairs)
from solver.inside import empty_penetrations, find_penetrations
from solver.pose import (RotationBounds, apply_pose, pose_deviation, pose_model, pose_step, prior_weights,
                         residual_jacobian)
from solver.segmentation import joints, part_geometry
from solver_cases import case, inputs

CASE = "hands_on_hips_thin_to_big"
UP = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def setup():
    """Contact residuals of the naive transfer (it penetrates) against the source's contacts, in heights."""
    inp = inputs(CASE)
    h = np.ptp(inp.source_rest[:, 1])
    rest, pose, V = inp.source_rest / h, inp.source_pose / h, case(CASE).meshes["target_pose_naive"] / h
    seg, F = inp.segmentation, inp.faces
    geo = part_geometry(F, seg, len(V))
    testable = checked_pairs(seam_free_pairs(rest, F, seg, geo, 0.03), pose, seg, geo, "winding")
    ground = pose[:, 1].min() + 0.004  # a little above the feet, so ground repulsion is active too
    contacts = record_contacts(pose, geo, testable, 0.005, UP, ground, seg.labels)
    pens = find_penetrations(V, geo, testable, "winding")
    res = contact_residuals(V, pens, contacts, 0.005, UP, ground, ContactWeights(1.0, 0.1, 1.0, 0.1))
    model = pose_model(seg, root_rotation=True, root_translation=True)
    return V, seg, geo, res, model


def test_every_kind_of_residual_is_present(setup):
    _, _, _, res, _ = setup
    assert set(np.unique(res.kind)) >= {0, 1, 3}


def test_jacobian_matches_finite_differences(setup):
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    J = residual_jacobian(res, V, seg.labels, c, model)
    linear = lambda X: np.einsum("mj,mj->m", res.u, np.subtract(*res.points(X))) - res.offset
    rng = np.random.default_rng(0)
    for _ in range(3):
        delta = rng.normal(size=model.n_vars) * 1e-6
        change = linear(apply_pose(V, delta, c, model)) - linear(V)
        assert np.abs(change - J @ delta).max() < 1e-3 * np.abs(J @ delta).max()


@pytest.mark.parametrize("method,rate", [("gauss-newton", 0.0), ("gradient", 0.01)])
def test_one_step_lowers_the_contact_energy(setup, method, rate):
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    before = sum(res.energies(V))
    bounds = RotationBounds(len(model.rotating), 0.05, adaptive=True)
    after = sum(res.energies(apply_pose(V, pose_step(res, V, seg.labels, c, model, method, rate or 1.0, 1e-3, bounds,
                                                     0.005), c, model)))
    assert after < before


def test_pose_deviation_measures_each_joint_turn(setup):
    """Turning the left forearm's subtree by a known rotation shows on the forearm's joint only."""
    V, seg, geo, _, model = setup
    c = joints(V, seg, geo)
    k = list(model.rotating).index(seg.parts.index("forearm_l"))
    delta = np.zeros(model.n_vars)
    delta[3 * k:3 * k + 3] = [0.1, -0.2, 0.05]
    d = pose_deviation(apply_pose(V, delta, c, model), V, seg.labels, model)
    assert np.abs(d[k] - delta[3 * k:3 * k + 3]).max() < 1e-6
    assert np.abs(np.delete(d, k, axis=0)).max() < 1e-6


def test_prior_turns_a_free_joint_back(setup):
    """With no residual at all, the prior's step turns a turned joint back towards the reference."""
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    k = list(model.rotating).index(seg.parts.index("head"))
    delta = np.zeros(model.n_vars)
    delta[3 * k:3 * k + 3] = [0.0, 0.3, 0.0]
    turned = apply_pose(V, delta, c, model)
    none = res.__class__(*(getattr(res, f)[:0] for f in res.__dataclass_fields__))
    before = pose_deviation(turned, V, seg.labels, model)
    step = pose_step(none, turned, seg.labels, joints(turned, seg, geo), model, "gauss-newton", 1.0, 0.1,
                     RotationBounds(len(model.rotating), 0.05, adaptive=False), 0.005, before,
                     np.ones(len(model.rotating)))
    after = pose_deviation(apply_pose(turned, step, joints(turned, seg, geo), model), V, seg.labels, model)
    assert np.linalg.norm(after[k]) < np.linalg.norm(before[k]) - 0.04


def test_prior_holds_contact_joints_by_its_fraction(setup):
    """The root and the joints no contact needs get the whole prior, the joints above a contact part the fraction."""
    _, seg, _, _, model = setup
    w = prior_weights(model, np.array([seg.parts.index("hand_l")]), 2.0, 0.25)
    needed = {"belly", "chest", "upper_arm_l", "forearm_l", "hand_l"}  # hips is the root
    assert {seg.parts[p]: x for p, x in zip(model.rotating, w)} == {
        seg.parts[p]: 0.5 if seg.parts[p] in needed else 2.0 for p in model.rotating}


def test_damped_translation_shifts_the_body_less(setup):
    """Undamped, the translation takes the ground residuals' whole step (in a sequence it overshot from one
    iteration to the next); damped like a rotation it takes a part of it, and the contact energy still falls."""
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)

    def step(damping):
        return pose_step(res, V, seg.labels, c, model, "gauss-newton", 1.0, 0.1,
                         RotationBounds(len(model.rotating), 0.05, adaptive=False), 0.02, translation_damping=damping)
    free, damped = step(0.0), step(1.0)
    assert np.linalg.norm(free[-3:]) > 1e-4
    assert np.linalg.norm(damped[-3:]) < 0.5 * np.linalg.norm(free[-3:])
    assert sum(res.energies(apply_pose(V, damped, c, model))) < sum(res.energies(V))


def test_pinned_contact_is_free_within_its_slack():
    V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    contacts = SourceContacts(pairs=np.zeros((0, 2), np.int64), faces=np.zeros((0, 3), np.int64),
                              bary=np.zeros((0, 3)), ground=np.array([0, 1]))
    pinned = contacts.pin(np.array([0, 1]), V + [[0.001, 0.0, 0.0], [0.004, 0.0, 0.0]], slack=0.002)
    res = contact_residuals(V, empty_penetrations(), pinned, 0.005, UP, None, ContactWeights(1.0, 1.0, 1.0, 1.0))
    assert list(res.a) == [1] and list(res.kind) == [4]
    assert np.allclose(res.values(V), [0.002])  # 4 mm from its pin, 2 mm beyond the slack
