"""ARAP's compiled local step (solver.terms.local_step) against the numpy reference (solver.terms.arap)."""
import numpy as np
import pytest
import trimesh

from solver.terms.arap import arap_step, fit_rotations, pose_residual_references, rotated_spokes
from solver.terms.components import component_bridges
from solver.terms.local_step import local_step_spokes
from solver_cases import inputs


@pytest.fixture(scope="module")
def belly():
    inp = inputs("hand_on_belly")
    return inp, arap_step(inp.target_rest, inp.faces, component_bridges(inp.target_rest, inp.faces), 0.1)


def _both(step, V, first, second):
    """(numpy's spokes, the compiled ones), each with E_arap at V: numpy's from its own pass over the edges."""
    spokes = rotated_spokes(step, fit_rotations(step, V, first, second), first, second)
    d = V[step.edges[:, 0]] - V[step.edges[:, 1]]
    energy = np.sum(step.weights * (np.sum((d - spokes[0]) ** 2, axis=1) + np.sum((d - spokes[1]) ** 2, axis=1))) / 2
    return (*spokes, energy), local_step_spokes(step.edges, step.weights, V, first, second)


def test_the_local_step_turns_the_spokes_as_the_numpy_reference(belly):
    inp, step = belly
    # the 'delta' references: each edge seen differently from its two ends, as a pose solve has them
    first, second = pose_residual_references(step, inp.source_rest, inp.source_pose)
    reference, compiled = _both(step, inp.source_pose, first, second)
    for a, b in zip(reference[:2], compiled[:2]):
        np.testing.assert_allclose(b, a, atol=1e-12)
    np.testing.assert_allclose(compiled[2], reference[2], rtol=1e-10)
    assert reference[2] > 1e-6  # the target's edges are not the pose's: a real energy to agree on
    assert np.abs(reference[0] - first).max() > 0.01  # the pose does turn the spokes


def test_a_mirrored_mesh_takes_the_reflection_fallback_alike(belly):
    inp, step = belly
    mirrored = inp.source_pose * np.array([-1.0, 1.0, 1.0])  # every best orthogonal map is a reflection
    reference, compiled = _both(step, mirrored, step.target, step.target)
    for a, b in zip(reference, compiled):
        np.testing.assert_allclose(b, a, atol=1e-9)


def test_flat_neighbourhoods_take_the_svd_fallback_alike():
    """A subdivided box: the vertices inside its faces have all their spokes in one plane, so S has rank two
    (det 0, the Newton iteration cannot converge) and both paths take their SVD, the compiled one its own."""
    box = trimesh.creation.box().subdivide().subdivide().subdivide()
    V, F = np.asarray(box.vertices), np.asarray(box.faces, np.int64)
    step = arap_step(V, F, np.zeros((0, 2), np.int64), 0.1)
    X = V @ np.array([[0.9, 0.1, 0.0], [-0.1, 1.1, 0.05], [0.0, 0.0, 1.2]])  # sheared: not a rotation of V
    i, j = step.edges[:, 0], step.edges[:, 1]
    d = (step.weights[:, None] * (X[i] - X[j]))[:, :, None]
    S = step.first @ (d * step.target[:, None, :]).reshape(-1, 9) + step.second @ (d * step.target[:, None, :]).reshape(-1, 9)
    flat = np.abs(np.linalg.det(S.reshape(-1, 3, 3))) < 1e-12 * np.linalg.norm(S, axis=1) ** 3
    assert flat.sum() > len(V) / 2
    reference, compiled = _both(step, X, step.target, step.target)
    for a, b in zip(reference, compiled):
        np.testing.assert_allclose(b, a, atol=1e-12)
