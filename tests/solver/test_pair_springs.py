"""The contact pairs held in the ARAP global step (solver.terms.arap.PairSprings) on a real contact case:
the Woodbury step with its volume constraint is the exact solve of the constrained system with the springs
(to the store's float32), and it reads the store of (L + αI)⁻¹ Cᵀ in place."""
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from solver.solve.transfer import prepare_template
from solver.terms.contact_setup import contact_setup as pose_contacts
from solver.io.cases import case_options
from solver.terms.arap import (apply_arap_step, constrained_step, pair_springs, rotated_spokes, spring_volume,
                               volume_constraint)
from solver.terms.contact import KEPT_FACTOR
from solver.terms.contact_groups import held_contacts
from solver.terms.volume import part_volumes
from solver_cases import case, inputs

NAME = "hands_on_hips_big_to_thin"  # the heavy source's hands on a thin target: on its naive pose every pair drifts


@pytest.fixture(scope="module")
def springs_on_naive_pose():
    """(template, springs of the case's held contact pairs, the naive transfer's vertices in height units, the
    volume constraint there, the volume gap a step closes: a tenth of the parts' way to the target's)."""
    inp, options = inputs(NAME), case_options(case(NAME))
    tp = prepare_template(inp.source_rest, inp.target_rest, inp.faces, inp.segmentation, options)
    t = options.contact_threshold_ratio
    _, recorded, groups = pose_contacts(tp.source_rest, inp.source_pose / tp.scale, inp.faces, inp.segmentation,
                                        tp.geometry, tp.seam_free, options, None)
    contacts = held_contacts(recorded, groups)
    springs = pair_springs(tp.shape.data, contacts.pairs[:, 0], contacts.faces, contacts.bary,
                           tp.weights.attraction / options.gamma_shape, KEPT_FACTOR * t)
    V = case(NAME).meshes["target_pose_naive"].astype(float) / tp.scale
    constraint = volume_constraint(tp.shape.data, tp.shape.volume_gradients(V))
    gap = 0.1 * (tp.target_volumes - part_volumes(V, tp.geometry, inp.segmentation.n_parts))
    return tp, springs, V, constraint, gap


def _step(tp, springs, V, constraint, gap):
    """The global step at V with the springs beyond reach there and the volume gap closed, those springs, the
    spokes (every rotation the identity)."""
    step = tp.shape.data
    spokes = rotated_spokes(step, np.repeat(np.eye(3)[None], len(V), axis=0), step.target, step.target)
    active = springs.active(V)
    x = constrained_step(apply_arap_step(step, spokes, V), V, constraint, gap, active,
                         spring_volume(constraint, springs))
    return x, active, spokes


def test_the_springs_step_is_the_exact_solve_with_them(springs_on_naive_pose):
    tp, springs, V, constraint, gap = springs_on_naive_pose
    x, active, spokes = _step(tp, springs, V, constraint, gap)
    assert len(active.far) > 200  # the case's drifting hands: nearly every pair is held
    step, C = tp.shape.data, springs.pairs[active.far]
    A = step.signed @ sp.diags(step.weights) @ step.signed.T + step.alpha * sp.identity(len(V))
    b = step.signed @ ((0.5 * step.weights)[:, None] * (spokes[0] + spokes[1])) + step.alpha * V
    # the constrained system itself, x y z interleaved per vertex as the gradients G (3n, k) are:
    # [H ⊗ I₃, G; Gᵀ, 0] [x; μ] = [b + w Cᵀ d; gap + Gᵀ V]
    H = sp.kron(A + springs.weight * C.T @ C, sp.identity(3))
    G = sp.csr_matrix(constraint.gradients)
    kkt = sp.bmat([[H, G], [G.T, None]]).tocsc()
    rhs = np.r_[(b + springs.weight * C.T @ active.targets).ravel(), gap + constraint.gradients.T @ V.ravel()]
    exact = spsolve(kkt, rhs)[:V.size].reshape(V.shape)
    # the store's float32 (arap.STORE_DTYPE) costs ~1e-7 of the height (float64: 1e-12), 0.2 µm at 1.75 m
    assert np.abs(x - exact).max() < 1e-6 * np.abs(exact).max()
    assert np.abs(constraint.gradients.T @ (x - V).ravel() - gap).max() < 1e-5 * np.abs(gap).max()  # float32 again
    assert np.abs(gap).max() > 1e-6 * np.abs(tp.target_volumes).max()  # a real gap to close
    # only the pairs that went beyond reach were back-solved, each once
    assert springs.count == len(active.far)
    assert sorted(springs.slot[active.far]) == list(range(springs.count))


def test_a_step_reads_the_store_in_place(springs_on_naive_pose):
    tp, springs, V, constraint, gap = springs_on_naive_pose
    _step(tp, springs, V, constraint, gap)  # the columns solved once
    tracemalloc.start()
    _, active, _ = _step(tp, springs, V, constraint, gap)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # M_S gathered would take n × s doubles (about 28 MB here); a step's own arrays are a few (n, 3)
    assert peak < len(V) * len(active.far) * 8 / 4
