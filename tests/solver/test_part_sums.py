"""The compiled per-part sums (solver.part_sums) against numpy, the reference, on a real posed body."""
import numpy as np

from solver.part_sums import part_moments
from solver_cases import inputs


def test_part_moments_are_numpys_sums_part_by_part():
    inp = inputs("hands_on_hips_thin_to_big")
    X, Y, labels, k = inp.source_pose, inp.target_rest, inp.segmentation.labels, inp.segmentation.n_parts
    count, sx, sy, sxy = part_moments(X, Y, labels, k + 1)  # one part more than the labels use: all zero
    for p in range(k):
        x, y = X[labels == p], Y[labels == p]
        assert count[p] == len(x) > 0
        np.testing.assert_allclose(sx[p], x.sum(0), rtol=1e-12)
        np.testing.assert_allclose(sy[p], y.sum(0), rtol=1e-12)
        np.testing.assert_allclose(sxy[p], x.T @ y, rtol=1e-12, atol=1e-12)
    assert count[k] == 0 and not sx[k].any() and not sxy[k].any()
