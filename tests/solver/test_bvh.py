"""The refitted part trees (solver.bvh) against libigl, the reference: closest points and winding numbers.

On a bundled pose's parts, with trees split at the rest pose and refitted at the posed one, as the solver
uses them: the answers must not depend on where the tree was split.
"""
import igl
import numpy as np
import pytest

from solver.bvh import WINDING_EXACT_BAND, closest, refit, triangle_tree, winding_numbers
from solver.segmentation import part_geometry
from solver_cases import inputs


@pytest.fixture(scope="module")
def posed_parts():
    """(name, closed points at the pose, closed faces, tree split at rest, which faces are caps) per part."""
    inp = inputs("hand_on_belly")
    at_rest = part_geometry(inp.faces, inp.segmentation, inp.source_rest)
    X = at_rest.extended(inp.source_pose)
    return [(name, X[at_rest.points(q)], at_rest.local_closed(q), at_rest.part_trees[q], at_rest.part_caps[q])
            for q, name in enumerate(inp.segmentation.parts)]


def _queries(X: np.ndarray, seed: int, spread: float = 0.02, m: int = 400) -> np.ndarray:
    """m points scattered within a few cm of the part's points (its surface on either side)."""
    rng = np.random.default_rng(seed)
    return X[rng.integers(0, len(X), m)] + rng.normal(0.0, spread, (m, 3))


def test_closest_points_match_libigl_on_every_posed_part(posed_parts):
    for q, (name, X, F, tree, caps) in enumerate(posed_parts):
        P = _queries(X, q)
        near = closest(tree, refit(tree, X), X, P)
        sq, face, C = igl.point_mesh_squared_distance(P, X, F)
        np.testing.assert_allclose(near.sq, sq, rtol=1e-9, atol=1e-15, err_msg=name)
        on = np.einsum("mi,mij->mj", near.bary, X[F[near.face]])
        np.testing.assert_allclose(on, C, atol=1e-9, err_msg=name)
        # the surface alone (caps skipped), as penetration depths and contacts read it
        surface = closest(tree, refit(tree, X), X, P, skip=caps)
        np.testing.assert_allclose(surface.sq, igl.point_mesh_squared_distance(P, X, F[~caps])[0], rtol=1e-9,
                                   atol=1e-15, err_msg=name)
        assert not caps[surface.face].any()


def test_a_bounded_search_finds_exactly_the_points_within_the_bound(posed_parts):
    name, X, F, tree, _ = posed_parts[0]
    P = _queries(X, 1)
    every = closest(tree, refit(tree, X), X, P)
    bound = float(np.median(np.sqrt(every.sq)))
    within = closest(tree, refit(tree, X), X, P, within=bound)
    found = np.isfinite(within.sq)
    np.testing.assert_array_equal(found, every.sq <= bound * bound)
    assert 0 < found.sum() < len(P)
    np.testing.assert_allclose(within.sq[found], every.sq[found])
    assert (within.face[~found] == -1).all()


def test_winding_numbers_tell_inside_as_the_exact_winding_number_on_every_posed_part(posed_parts):
    for q, (name, X, F, tree, _) in enumerate(posed_parts):
        P = _queries(X, 100 + q)
        w = winding_numbers(tree, refit(tree, X), X, P)
        exact = igl.winding_number(X, F, P)
        np.testing.assert_array_equal(w > 0.5, exact > 0.5, err_msg=name)
        assert np.abs(w - exact).max() < WINDING_EXACT_BAND, name  # the far nodes' dipoles: close, not exact
        assert (exact > 0.5).sum() > 20, name  # the points do probe both sides


def test_a_refit_answers_as_a_tree_split_where_the_mesh_is(posed_parts):
    name, X, F, rest_tree, _ = next(p for p in posed_parts if p[0] == "upper_arm_r")
    posed_tree = triangle_tree(X, F)
    P = _queries(X, 7)
    a, b = closest(rest_tree, refit(rest_tree, X), X, P), closest(posed_tree, refit(posed_tree, X), X, P)
    np.testing.assert_allclose(a.sq, b.sq, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(winding_numbers(rest_tree, refit(rest_tree, X), X, P),
                               winding_numbers(posed_tree, refit(posed_tree, X), X, P), atol=0.05)
