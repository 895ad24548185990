"""The last step of a transfer: shallow penetrations left by the iteration pushed out, locally."""
import numpy as np

from solver.io.cases import case_options
from solver.evaluation.metrics import counted_penetrations, evaluate_case, metric_setup
from solver.solve.resolve import ResolveOptions, resolve_penetrations
from solver_cases import case, inputs, solved

NAME = "hand_on_belly"  # the hand pressed on the belly: the iteration leaves a few vertices inside


def test_pressed_contact_is_resolved_without_losing_it():
    options = case_options(case(NAME))
    setup = metric_setup(inputs(NAME), options)
    pressed = solved(NAME, resolve_penetrations=False).vertices
    before = evaluate_case(case(NAME), pressed, options, setup)
    assert before["penetration"]["non_adjacent"]["vertices"] > 0
    assert before["penetration"]["below_ground"]["vertices"] > 0
    pens, _ = counted_penetrations(pressed, setup)
    clearance, radius = 0.05 * setup.t, 2.0 * setup.t
    V, left = resolve_penetrations(pressed, setup.faces, setup.geo, setup.testable,
                                   ResolveOptions("winding", clearance, radius, setup.up, setup.ground))
    assert len(left) == 0
    after = evaluate_case(case(NAME), V, options, setup)
    assert after["penetration"]["non_adjacent"]["vertices"] == 0
    assert after["penetration"]["adjacent_off_seam"]["vertices"] == 0
    assert after["penetration"]["below_ground"]["vertices"] == 0
    # A dent moves a surface by a few mm: a pair at the edge of 2t may cross it, no more.
    assert after["contacts"]["pairs_kept"] >= before["contacts"]["pairs_kept"] - 1
    assert after["contacts"]["pairs_kept_fraction"] >= 0.9
    assert after["contacts"]["ground_kept"] == before["contacts"]["ground_kept"]
    moved = np.linalg.norm(V - pressed, axis=1)
    # No vertex moves further than the deepest penetration (plus its clearance, a few rounds' worth) ...
    assert moved.max() <= max(before["penetration"]["non_adjacent"]["max_depth_mm"],
                              before["penetration"]["below_ground"]["max_depth_mm"]) / 1000 + 4 * clearance
    # ... and the dent is local: a few hundred vertices of 13,718, none far from where a vertex was inside.
    assert 0 < np.count_nonzero(moved > 0) < 0.1 * len(V)
    far = np.linalg.norm(pressed - pressed[pens.vertex[0]], axis=1) > 0.5
    low = pressed[:, 1] > setup.ground + 0.2
    assert np.all(moved[far & low] == 0)
    assert abs(after["shape"]["edge_error_mean_pct"] - before["shape"]["edge_error_mean_pct"]) < 0.1


def test_nothing_to_resolve_changes_nothing():
    setup = metric_setup(inputs(NAME), case_options(case(NAME)))
    V = case(NAME).meshes["target_rest"]
    out, left = resolve_penetrations(V, setup.faces, setup.geo, setup.testable,
                                     ResolveOptions("winding", 1e-4, 0.02, setup.up, None))
    assert len(left) == 0
    assert np.array_equal(out, V)
