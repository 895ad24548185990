"""The rigid pose step: exact analytic Jacobian, and contact energy going down."""
import numpy as np
import pytest
from scipy.linalg import eigh

from solver.terms.contact import (ContactWeights, SourceContacts, checked_pairs, contact_residuals, record_contacts,
                            seam_free_pairs)
from solver.terms.inside import empty_penetrations, find_penetrations
from solver.solve.pose import (PosePrior, PoseStepOptions, RotationBounds, apply_pose, displacement_metric,
                               free_turn_prior, held_rows, pose_deviation, pose_model, pose_step, prior_metric,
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
    geo = part_geometry(F, seg, V)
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


def _numpy_jacobian(res, V, labels, joints, model):
    """residual_jacobian as numpy has it (the compiled one's reference): every rotating part's column block at once."""
    cross = lambda x, y: np.cross(x, y)
    anc = model.ancestors[model.rotating]  # (r, k)
    on_a = anc[:, labels[res.a]].T.astype(float)  # (m, r)
    J_rot = on_a[:, :, None] * cross(V[res.a], res.u)[:, None, :]
    moved = on_a
    for corner in range(3):
        w = (res.b_bary[:, corner] * res.has_b)[:, None] * anc[:, labels[res.b_faces[:, corner]]].T
        J_rot -= w[:, :, None] * cross(V[res.b_faces[:, corner]], res.u)[:, None, :]
        moved = moved - w
    J_rot -= moved[:, :, None] * cross(joints[model.rotating][None, :, :], res.u[:, None, :])
    J = J_rot.reshape(len(res.a), -1)
    return np.hstack([J, res.u * (1.0 - res.has_b)[:, None]]) if model.translate else J


def test_the_compiled_jacobian_is_numpys(setup):
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    for m in (model, pose_model(seg, root_rotation=False, root_translation=False)):
        J = residual_jacobian(res, V, seg.labels, c, m)
        reference = _numpy_jacobian(res, V, seg.labels, c, m)
        assert J.shape == reference.shape == (len(res.a), m.n_vars)
        np.testing.assert_allclose(J, reference, rtol=1e-12, atol=1e-13 * np.abs(reference).max())
    assert res.has_b.any() and not res.has_b.all()  # pairs with a point B and ground rows without


@pytest.mark.parametrize("method,rate", [("gauss-newton", 0.0), ("gradient", 0.01)])
def test_one_step_lowers_the_contact_energy(setup, method, rate):
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    before = sum(res.energies(V))
    bounds = RotationBounds(len(model.rotating), 0.05, adaptive=True)
    step = PoseStepOptions(method, rate or 1.0, 1e-3, 0.005)
    after = sum(res.energies(apply_pose(V, pose_step(res, V, c, model, bounds, step), c, model)))
    assert after < before


def _no_turns(seg):
    return np.tile(np.eye(3), (seg.n_parts, 1, 1))


def test_pose_deviation_measures_each_joint_turn(setup):
    """Turning the left forearm's subtree by a known rotation shows on the forearm's joint only, unless the
    hand is held in the world: then the hand shows it too."""
    V, seg, geo, _, model = setup
    c = joints(V, seg, geo)
    k = list(model.rotating).index(seg.parts.index("forearm_l"))
    hand = list(model.rotating).index(seg.parts.index("hand_l"))
    delta = np.zeros(model.n_vars)
    delta[3 * k:3 * k + 3] = [0.1, -0.2, 0.05]
    turned = apply_pose(V, delta, c, model)
    d = pose_deviation(turned, V, _no_turns(seg), seg.labels, model, np.zeros(seg.n_parts, bool))
    assert np.abs(d[k] - delta[3 * k:3 * k + 3]).max() < 1e-6
    assert np.abs(np.delete(d, k, axis=0)).max() < 1e-6
    in_world = np.array([p == "hand_l" for p in seg.parts])
    d = pose_deviation(turned, V, _no_turns(seg), seg.labels, model, in_world)
    assert np.abs(d[hand] - delta[3 * k:3 * k + 3]).max() < 1e-6


def test_prior_turns_a_free_joint_back(setup):
    """With no residual at all, the prior's step turns a turned joint back towards the reference."""
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)
    k = list(model.rotating).index(seg.parts.index("head"))
    delta = np.zeros(model.n_vars)
    delta[3 * k:3 * k + 3] = [0.0, 0.3, 0.0]
    turned = apply_pose(V, delta, c, model)
    none = res.__class__(*(getattr(res, f)[:0] for f in res.__dataclass_fields__))
    held = np.zeros(seg.n_parts, bool)
    before = pose_deviation(turned, V, _no_turns(seg), seg.labels, model, held)
    c = joints(turned, seg, geo)
    prior = prior_metric(turned, seg.labels, c, model, np.zeros(seg.n_parts, bool), 1.0, 0.0)
    step = pose_step(none, turned, c, model, RotationBounds(len(model.rotating), 0.05, adaptive=False),
                     PoseStepOptions("gauss-newton", 1.0, 0.1, 0.005), PosePrior(before, prior))
    after = pose_deviation(apply_pose(turned, step, c, model), V, _no_turns(seg), seg.labels, model, held)
    assert np.linalg.norm(after[k]) < np.linalg.norm(before[k]) - 0.04


def test_prior_costs_what_a_turn_moves_off_the_chains(setup):
    """On a hand-to-hips chain the left arm's joints move only the chain (free with no chain fraction), the
    chest carries the head and the other arm (dear); the chain fraction adds that share of the chain's own
    motion, and the two parts sum to the whole displacement metric."""
    V, seg, geo, _, model = setup
    c = joints(V, seg, geo)
    chain = seg.chains([[seg.parts.index("hand_l"), seg.parts.index("hips")]])
    assert {seg.parts[p] for p in np.flatnonzero(chain)} == {"hand_l", "forearm_l", "upper_arm_l", "chest", "belly",
                                                             "hips"}
    block = {seg.parts[p]: 3 * x for x, p in enumerate(model.rotating)}
    free = prior_metric(V, seg.labels, c, model, chain, 2.0, 0.0)
    for part in ("upper_arm_l", "forearm_l", "hand_l"):
        assert np.abs(free[block[part]:block[part] + 3, block[part]:block[part] + 3]).max() == 0
    assert np.trace(free[block["chest"]:block["chest"] + 3, block["chest"]:block["chest"] + 3]) > 0
    whole = prior_metric(V, seg.labels, c, model, chain, 2.0, 1.0)
    assert np.allclose(whole, 2.0 * displacement_metric(V, seg.labels, c, model) / len(V))


def test_damped_translation_shifts_the_body_less(setup):
    """Undamped, the translation takes the ground residuals' whole step (in a sequence it overshot from one
    iteration to the next); damped like a rotation it takes a part of it, and the contact energy still falls."""
    V, seg, geo, res, model = setup
    c = joints(V, seg, geo)

    def step(damping):
        return pose_step(res, V, c, model, RotationBounds(len(model.rotating), 0.05, adaptive=False),
                         PoseStepOptions("gauss-newton", 1.0, 0.1, 0.02, translation_damping=damping))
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


def test_the_free_turn_of_an_arm_whose_hand_is_held_is_its_swing_about_the_shoulder_to_hand_line():
    """Both hands on the hips, at the source pose: of the upper arm's turns one moves the held pairs (almost)
    not at all, the swing about the line from the shoulder to the hand's contact, and free_turn_prior holds
    it (at 0.64 of the prior: its ratio is 0.06, the palm has a width), the two turns that carry the hand off
    the hip hardly."""
    inp = inputs(CASE)
    h = np.ptp(inp.source_rest[:, 1])
    rest, pose, seg, F = inp.source_rest / h, inp.source_pose / h, inp.segmentation, inp.faces
    geo = part_geometry(F, seg, pose)
    testable = checked_pairs(seam_free_pairs(rest, F, seg, geo, 0.03), pose, seg, geo, "winding")
    contacts = record_contacts(pose, geo, testable, 0.005, UP, None, seg.labels)
    res = contact_residuals(pose, find_penetrations(pose, geo, testable, "winding"), contacts, 0.005, UP, None,
                            ContactWeights(1.0, 0.1, 1.0, 0.1))
    model = pose_model(seg, root_rotation=True, root_translation=True)
    c = joints(pose, seg, geo)
    chain = seg.chains(np.column_stack([seg.labels[contacts.pairs[:, 0]], seg.labels[contacts.faces[:, 0]]]))
    weight = 3.0
    P = free_turn_prior(pose, seg.labels, c, model, chain, held_rows(contacts, res), weight, 0.05)
    M = displacement_metric(pose, seg.labels, c, model) / len(pose)

    def held(name):
        """(3,) how much of weight × the body's displacement each turn of ``name`` costs, and the turns."""
        j = 3 * int(np.flatnonzero(model.rotating == seg.parts.index(name))[0])
        return eigh(P[j:j + 3, j:j + 3], M[j:j + 3, j:j + 3])
    share, turns = held("upper_arm_l")
    assert share[-1] > 0.5 * weight and share[-2] < 0.01 * weight, share
    hand = contacts.pairs[seg.labels[contacts.pairs[:, 0]] == seg.parts.index("hand_l"), 0]
    axis = pose[hand].mean(axis=0) - c[seg.parts.index("upper_arm_l")]
    swing = turns[:, -1]
    assert abs(swing @ axis) / np.linalg.norm(swing) / np.linalg.norm(axis) > np.cos(np.radians(2.0))
