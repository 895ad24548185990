"""The SPD factorisation under every global step (solver.sparse_solve): with METIS's nested-dissection order it
solves the ARAP system of a real body exactly, the same every time, and its compiled substitution through L D Lᵀ
agrees with SuperLU's own solve of the same factors, the reference (its speed: bench.scaling)."""
import numpy as np
import scipy.sparse as sp

from solver.io.cases import case_inputs
import pytest

from solver.sparse_solve import factor_spd, nested_dissection, superlu_spd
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



@pytest.mark.parametrize("columns", [None, 1, 3, 51])  # one vector, a column, a step's x y z, a volume refresh
def test_the_compiled_substitution_is_superlus_solve(columns):
    inp = case_inputs(case("hands_on_hips_thin_to_big"))
    V = inp.target_rest / np.ptp(inp.source_rest[:, 1])
    A = _arap_matrix(V, inp.faces)
    lu, order = superlu_spd(A)
    inverse = np.argsort(order)
    shape = (len(V),) if columns is None else (len(V), columns)
    B = np.random.default_rng(1).normal(size=shape)
    X = factor_spd(A, order)(B)
    reference = lu.solve(B[order])[inverse]
    assert X.shape == B.shape
    assert np.abs(X - reference).max() < 1e-12 * np.abs(reference).max()
    assert np.abs(X).max() > np.abs(B).max()  # (L + αI)⁻¹ with α ≪ 1 amplifies: not an identity
