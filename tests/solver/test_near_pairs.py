"""The inside tests between two searches of the near pairs: only the pairs that may have crossed a surface are
retested, and the penetrations are the same as testing every near pair."""
import numpy as np
import pytest

from solver.terms.contact import checked_pairs, seam_free_pairs
from solver.terms.inside import find_penetrations, near_pairs
from solver.segmentation import part_geometry
from solver_cases import case, inputs

CASE = "hands_on_hips_thin_to_big"
MARGIN = 0.02


@pytest.fixture(scope="module")
def setup():
    """Heights-scaled source pose and naive transfer (its hands 6 cm inside the hips), the testable pairs."""
    inp = inputs(CASE)
    h = np.ptp(inp.source_rest[:, 1])
    rest, pose, naive = inp.source_rest / h, inp.source_pose / h, case(CASE).meshes["target_pose_naive"] / h
    geo = part_geometry(inp.faces, inp.segmentation, pose)
    testable = checked_pairs(seam_free_pairs(rest, inp.faces, inp.segmentation, geo, 0.03), pose,
                             inp.segmentation, geo, "winding")
    return pose, naive, geo, testable


def _pairs(pens):
    return sorted(zip(pens.vertex.tolist(), pens.part.tolist()))


def test_near_pairs_carry_what_cannot_have_changed(setup):
    """Searched on the way from the source pose to the naive transfer, then moved further by less than half
    the margin (a translation of everything on top, which moves nothing towards anything): the same
    penetrations, depths and closest faces as a winding test of every near pair, with part of the pairs
    not retested."""
    pose, naive, geo, testable = setup
    at = pose + 0.5 * (naive - pose)
    near = near_pairs(at, geo, testable, MARGIN, "winding")
    mask = np.zeros_like(testable)
    mask[near.part, near.vertex] = True
    direction = naive - pose
    step = 0.45 * MARGIN / np.linalg.norm(direction, axis=1).max()
    for share in (0.25, 0.5, 1.0):
        V = at + share * step * direction + np.array([0.3, -0.2, 0.1])
        moved = near.moved(V)
        assert moved.max() < MARGIN / 2
        pens = near.penetrations(V, geo, "winding")
        every = find_penetrations(V, geo, mask, "winding")
        assert len(every) > 50 and _pairs(pens) == _pairs(every)
        assert np.allclose(pens.depth, every.depth) and (pens.faces == every.faces).all()
    points = {q: geo.points(q) for q in np.unique(near.part)}
    surface = {q: moved[p[p < len(V)]].max() for q, p in points.items()}
    retested = near.distance <= moved[near.vertex] + np.array([surface[q] for q in near.part])
    assert 0 < retested.sum() < len(near.part)
