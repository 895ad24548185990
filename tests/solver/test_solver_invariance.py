"""The result does not depend on units, on a rigid motion of the inputs, or on the run."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver.options import preset_options
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import transfer
from solver_cases import inputs

CASE = "hands_on_hips_thin_to_big"
ITERS = 12


def _moved(inp: TransferInputs, f) -> TransferInputs:
    return TransferInputs(f(inp.source_rest), f(inp.source_pose), f(inp.target_rest), inp.faces, inp.segmentation)


@pytest.fixture(scope="module", params=["default", "paper"])
def reference(request):
    options = preset_options(request.param, max_iterations=ITERS, min_iterations=ITERS)
    return options, transfer(inputs(CASE), options)


def _height(V):
    return np.ptp(V[:, 1])


def test_same_result_in_centimetres(reference):
    options, ref = reference
    cm = transfer(_moved(inputs(CASE), lambda V: 100.0 * V), options)
    assert np.abs(cm.vertices / 100.0 - ref.vertices).max() < 1e-6 * _height(ref.vertices)
    assert cm.contacts == ref.contacts and cm.iterations == ref.iterations


def test_result_moves_with_the_inputs(reference):
    """Rotate and translate all three inputs, with the up axis rotated along (+Y becomes +Z)."""
    options, ref = reference
    R = Rotation.from_euler("x", 90, degrees=True) * Rotation.from_euler("y", 30, degrees=True)
    shift = np.array([0.3, -1.2, 2.0])
    moved = transfer(_moved(inputs(CASE), lambda V: R.apply(V) + shift), options.model_copy(update={"up": "z"}))
    error = np.linalg.norm(moved.vertices - (R.apply(ref.vertices) + shift), axis=1) / _height(ref.vertices)
    # Round-off differs with the axes, and can flip a vertex that grazes a surface in or out of the
    # contact set for one iteration; the result still agrees to a fraction of a millimetre.
    assert error.mean() < 1e-6 and error.max() < 5e-4


def test_deterministic(reference):
    options, ref = reference
    again = transfer(inputs(CASE), options)
    assert np.array_equal(again.vertices, ref.vertices)
    assert again.energy == ref.energy
