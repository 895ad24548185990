"""The part-volume gradients that the ARAP step's volume constraint is built on."""
import numpy as np

from solver.segmentation import part_geometry
from solver.terms.volume import part_volume_gradients, part_volumes
from solver_cases import inputs


def test_volume_gradients_are_the_derivatives_of_the_part_volumes():
    """On the posed body, the gradient of every part's volume against central differences of part_volumes
    at vertices of several parts (seam and cap-loop vertices among them, whose caps pass their share on)."""
    inp = inputs("hands_on_hips_thin_to_big")
    V = inp.source_pose / np.ptp(inp.source_rest[:, 1])
    geo = part_geometry(inp.faces, inp.segmentation, V)
    k = inp.segmentation.n_parts
    G = part_volume_gradients(V, geo, k)
    loops = np.unique(geo.loop_average.indices)
    rng = np.random.default_rng(0)
    picked = np.r_[rng.choice(len(V), 20, replace=False), rng.choice(loops, 10, replace=False)]
    h = 1e-6
    for v in picked:
        for axis in range(3):
            step = np.zeros_like(V)
            step[v, axis] = h
            numeric = (part_volumes(V + step, geo, k) - part_volumes(V - step, geo, k)) / (2 * h)
            assert np.allclose(G[v, axis], numeric, rtol=1e-6, atol=1e-9 * np.abs(G).max())
    # a vertex moves the volume of its own part, a cap-loop vertex also its neighbour's
    assert (np.count_nonzero(np.abs(G[loops]).max(axis=1) > 0, axis=1) >= 2).all()


def test_the_compiled_volume_sums_are_numpys():
    """The compiled per-part volumes and gradients against numpy's sums of the same tetrahedra (the reference),
    on the posed body: every part's volume, every vertex's gradient, caps passed on to their loops."""
    inp = inputs("hand_on_belly")
    V = inp.source_pose / np.ptp(inp.source_rest[:, 1])
    geo = part_geometry(inp.faces, inp.segmentation, V)
    k = inp.segmentation.n_parts
    X = geo.extended(V)
    T = X[geo.closed_faces]
    det = np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])) / 6.0
    volumes = np.bincount(geo.closed_part, weights=det, minlength=k)
    np.testing.assert_allclose(part_volumes(V, geo, k), volumes, rtol=1e-12)
    assert (volumes > 0).all()
    grad = np.zeros((len(X), 3, k))
    for corner in range(3):
        np.add.at(grad, (geo.closed_faces[:, corner], slice(None), geo.closed_part),
                  np.cross(T[:, (corner + 1) % 3], T[:, (corner + 2) % 3]) / 6.0)
    n = len(V)
    expected = grad[:n] + (geo.loop_average.T @ grad[n:].reshape(len(X) - n, -1)).reshape(n, 3, k)
    np.testing.assert_allclose(part_volume_gradients(V, geo, k), expected, rtol=1e-9, atol=1e-15)
