"""The Chebyshev acceleration of a cold solve: its weights, and what it buys on a real body."""
import sys

import numpy as np

from service_helpers import REPO

# bench/ is no installed package: the checkout's root on the path, however pytest was started
sys.path.append(str(REPO))
from bench.scaling import longest_split  # noqa: E402
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver.solve.chebyshev import Chebyshev
from solver.solve.transfer import transfer
from solver.io.cases import case_options
from solver_cases import case, inputs, solved


def test_the_weights_speed_up_a_linear_iteration_of_that_spectral_radius():
    # x ← M x + b with M symmetric, eigenvalues in [−0.8, 0.8]: the plain iteration shrinks the error
    # by 0.8 a step, the Chebyshev one by about 0.8 / (1 + √(1 − 0.8²)) = 0.5.
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(30, 30)))
    M = Q @ np.diag(np.linspace(-0.8, 0.8, 30)) @ Q.T
    b = rng.normal(size=(30, 3))
    fixed = np.linalg.solve(np.eye(30) - M, b)
    plain = accelerated = np.zeros((30, 3))
    cheb, older = Chebyshev(rho=0.8, start=1), None
    for k in range(1, 21):
        plain = M @ plain + b
        accelerated, older = cheb.extrapolate(k, M @ accelerated + b, older), accelerated
    start = np.abs(fixed).max()
    assert np.abs(plain - fixed).max() > 1e-3 * start
    assert np.abs(accelerated - fixed).max() < 1e-5 * start


def test_a_restart_takes_a_plain_step_then_the_weights_from_the_start():
    cheb = Chebyshev(rho=0.8, start=1)
    x0, x1, x2 = np.zeros((2, 3)), np.ones((2, 3)), 2 * np.ones((2, 3))
    first = cheb.extrapolate(1, x1, x0)
    assert np.isclose(cheb.omega, 2 / (2 - 0.64)) and np.allclose(first, cheb.omega * x1)
    cheb.restart()
    assert np.array_equal(cheb.extrapolate(2, x2, x1), x2)  # plain
    cheb.extrapolate(3, x2, x1)
    assert np.isclose(cheb.omega, 2 / (2 - 0.64))  # the first weight again, not the next of the old sequence


def test_22_accelerated_iterations_reach_the_shape_of_30_plain_ones():
    name = "hands_on_hips_thin_to_big"
    options = case_options(case(name))
    setup = metric_setup(inputs(name), options)
    fast, plain = solved(name), solved(name, chebyshev_rho=0.0, max_iterations=30)
    assert fast.iterations < plain.iterations
    ours, theirs = (evaluate_case(case(name), r.vertices, options, setup) for r in (fast, plain))
    assert ours["shape"]["edge_error_mean_pct"] <= theirs["shape"]["edge_error_mean_pct"]
    assert ours["contacts"]["pairs_kept"] >= theirs["contacts"]["pairs_kept"]
    assert ours["penetration"]["non_adjacent"]["vertices"] == 0


def test_a_hand_on_a_finer_mesh_stays_on_the_belly():
    """hand_on_belly with the longest third of its edges split (27k vertices, a tessellation never tuned on):
    the hand and forearm keep their pairs within 2t as 30 plain iterations do (100 % and 92 %), nothing
    inside. A restart that went on with the next weight instead of a plain step left 14 % of the hand's
    pairs beyond 2t and 4 vertices inside."""
    result = transfer(longest_split(inputs("hand_on_belly")), case_options(case("hand_on_belly")))
    kept = {g["id"]: g["kept_fraction"] for g in result.contact_groups if g["held"]}
    assert kept["belly~hand_l:0"] >= 0.95 and kept["belly~forearm_l:0"] >= 0.85
    assert result.penetrations["vertices_inside_other_parts"] == 0
