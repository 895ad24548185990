"""A solve whose iterates stop being finite stops at once with one clear SolveError naming the iteration and the
step (solver.solve.transfer.solve_pose), on the command line as one line (exit 2), instead of a traceback from
whatever the NaN reached next or a NaN result written."""
import dataclasses

import numpy as np
import pytest

from solver.errors import SolveError
from solver.solve.transfer import prepare_template, solve_pose
from solver.io.cases import case_options
from solver_cases import case, inputs

CASE = "hands_on_hips_thin_to_big"


class Poisoned:
    """A shape term whose step at iteration ``at`` leaves a NaN in one vertex (what an overflow does)."""

    def __init__(self, shape, at: int):
        self.shape, self.at, self.steps = shape, at, 0

    def for_pose(self, *args, **kwargs):
        return Poisoned(self.shape.for_pose(*args, **kwargs), self.at)

    def step(self, V, *args, **kwargs):
        self.steps += 1
        V = self.shape.step(V, *args, **kwargs)
        if self.steps == self.at:
            V = V.copy()
            V[1234, 1] = np.nan
        return V

    def __getattr__(self, name):
        return getattr(self.shape, name)


def test_a_nan_in_the_shape_step_stops_the_solve_naming_the_iteration():
    inp = inputs(CASE)
    options = case_options(case(CASE), max_iterations=6)
    template = prepare_template(inp.source_rest, inp.target_rest, inp.faces, inp.segmentation, options)
    poisoned = dataclasses.replace(template, shape=Poisoned(template.shape, at=3))
    with pytest.raises(SolveError, match=r"solve: diverged at iteration 3: the shape step .* gave non-finite "
                                         r"coordinates \(vertex 1234 first\)") as info:
        solve_pose(poisoned, inp.source_pose)
    assert info.value.iteration == 3 and info.value.source == "solve"
    # unpoisoned, the same template solves
    assert np.isfinite(solve_pose(template, inp.source_pose).vertices).all()


@pytest.mark.parametrize("weight", ["gamma_attraction", "gamma_contact"])
def test_an_option_at_its_edge_solves(weight):
    """A zero contact or attraction weight, which validation allows, holds the contacts with no spring: the
    springs' stiffness is the inverse of that weight (it made NaN, then an eigen decomposition failed)."""
    inp = inputs(CASE)
    result = solve_pose(prepare_template(inp.source_rest, inp.target_rest, inp.faces, inp.segmentation,
                                         case_options(case(CASE), max_iterations=4, **{weight: 0.0})),
                        inp.source_pose)
    assert np.isfinite(result.vertices).all() and all(np.isfinite(v).all() for v in result.energy.values())
