"""The SPD factorisation under every global step (solver.sparse_solve): with METIS's nested-dissection order it
solves the ARAP system of a real body exactly, the same every time (its speed: bench.scaling)."""
import numpy as np
import scipy.sparse as sp

from solver.io.cases import case_inputs
from solver.sparse_solve import factor_spd, nested_dissection
from solver.terms.arap import arap_step
from solver.terms.components import component_bridges
from solver_cases import case


def _arap_matrix(V, F):
    step = arap_step(V, F, component_bridges(V, F), 1e-3)
    return (step.signed @ sp.diags(step.weights) @ step.signed.T + 1e-3 * sp.identity(len(V))).tocsc()


def test_the_factor_solves_the_arap_system():
    inp = case_inputs(case("hand_on_belly"))
    V = inp.target_rest / np.ptp(inp.source_rest[:, 1])
    A = _arap_matrix(V, inp.faces)
    order = nested_dissection(A)
    assert sorted(order) == list(range(len(V)))
    B = np.random.default_rng(0).normal(size=(len(V), 5))
    X = factor_spd(A)(B)
    assert np.abs(A @ X - B).max() < 1e-9 * np.abs(B).max()
    assert np.array_equal(factor_spd(A)(B), X)  # the same order and bits every time

