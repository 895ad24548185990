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
