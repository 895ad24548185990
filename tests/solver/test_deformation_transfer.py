"""Deformation transfer (Sumner & Popović 2004) on the bundled body cases."""

import numpy as np
import pytest

from solver.io.cases import case_inputs, case_options, load_case
from solver.solve.deformation_transfer import deformation_transfer
from solver.evaluation.metrics import evaluate_case
from solver.io.transfer_inputs import TransferInputs
from solver_cases import EXAMPLES



@pytest.fixture(scope="module")
def step():
    case = load_case(EXAMPLES / "step_contact_free")
    return case, case_inputs(case)


def _relative(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.abs(A - B).max() / np.ptp(B, axis=0).max())


def test_transferring_a_pose_onto_its_own_rest_reproduces_it(step):
    _, inputs = step
    own = TransferInputs(inputs.source_rest, inputs.source_pose, inputs.source_rest,
                         inputs.faces, inputs.segmentation)
    assert _relative(deformation_transfer(own), inputs.source_pose) < 1e-6


def test_transferring_the_rest_pose_gives_the_target_rest(step):
    _, inputs = step
    rest = TransferInputs(inputs.source_rest, inputs.source_rest, inputs.target_rest,
                          inputs.faces, inputs.segmentation)
    assert _relative(deformation_transfer(rest), inputs.target_rest) < 1e-6


def test_result_has_the_targets_shape_and_the_sources_pose(step):
    case, inputs = step
    options = case_options(case)
    V = deformation_transfer(inputs)
    ours = evaluate_case(case, V, options)
    source = evaluate_case(case, case.meshes["source_pose"], options)
    assert ours["shape"]["edge_error_mean_pct"] < 0.2 * source["shape"]["edge_error_mean_pct"]
    assert ours["shape"]["volume_error_mean_pct"] < 0.2 * source["shape"]["volume_error_mean_pct"]
    # The naive body-model pose is the ground truth of this contact-free step.
    assert ours["pose"]["error_mean_mm"] < 0.5 * source["pose"]["error_mean_mm"]


def test_result_stands_where_the_source_stands(step):
    case, inputs = step
    V = deformation_transfer(inputs)
    root = inputs.segmentation.labels == inputs.segmentation.root
    offset = inputs.target_rest[root].mean(0) - inputs.source_rest[root].mean(0)
    assert np.allclose(V[root].mean(0), inputs.source_pose[root].mean(0) + offset, atol=1e-9)
    # As high as the body model's own posed target (this case's ground truth), within a few mm.
    assert abs(V[:, 1].min() - case.meshes["target_pose_naive"][:, 1].min()) < 0.003
