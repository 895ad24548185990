"""Quality measures on the bundled body cases: real geometry, known outcomes."""
import functools
import time

import numpy as np
import pytest

from solver.io.cases import case_inputs, case_options, load_case
from solver.evaluation.metrics import evaluate_case, measure, metric_setup, quality_report
from solver.io.transfer_inputs import TransferInputs
from solver_cases import EXAMPLES



@functools.cache
def loaded(name: str):
    """(case, options, metric setup) of a bundled case, loaded once per test session."""
    case = load_case(EXAMPLES / name)
    options = case_options(case)
    return case, options, metric_setup(case_inputs(case), options)


@pytest.fixture
def thin_to_big():
    return loaded("hands_on_hips_thin_to_big")


@pytest.fixture
def contact_free():
    return loaded("step_contact_free")


def test_source_pose_of_a_contact_free_step_is_clean(contact_free):
    case, options, setup = contact_free
    r = evaluate_case(case, case.meshes["source_pose"], options, setup)
    pen = r["penetration"]
    assert pen["non_adjacent"]["vertices"] == 0
    assert pen["adjacent_off_seam"]["vertices"] == 0
    assert pen["below_ground"]["vertices"] == 0
    assert r["contacts"]["ground"] > 0 and r["contacts"]["ground_kept_fraction"] == 1.0


@pytest.mark.parametrize("name", ["hands_on_hips_big_to_thin", "hands_on_hips_thin_to_big"])
def test_source_pose_keeps_all_its_own_contacts(name):
    case, options, setup = loaded(name)
    contacts = evaluate_case(case, case.meshes["source_pose"], options, setup)["contacts"]
    assert contacts["pairs"] > 0 and contacts["pairs_kept_fraction"] == 1.0


def test_naive_thin_to_big_penetrates_where_the_source_does_not(thin_to_big):
    case, options, setup = thin_to_big
    source = evaluate_case(case, case.meshes["source_pose"], options, setup)
    naive = evaluate_case(case, case.meshes["target_pose_naive"], options, setup)
    # The big body's hands sink into its hips where the thin one's rested on them.
    assert source["penetration"]["non_adjacent"]["vertices"] == 0
    assert naive["penetration"]["non_adjacent"]["vertices"] >= 20
    assert naive["penetration"]["non_adjacent"]["max_depth_mm"] > 1
    # ...but it has the target's shape, which the thin source pose has not.
    assert naive["shape"]["edge_error_mean_pct"] < 0.2 * source["shape"]["edge_error_mean_pct"]
    assert naive["shape"]["volume_error_mean_pct"] < 0.2 * source["shape"]["volume_error_mean_pct"]


def test_naive_big_to_thin_loses_the_contacts():
    case, options, setup = loaded("hands_on_hips_big_to_thin")
    # The thin body's hands hang clear of the hips the big one's rested on.
    contacts = evaluate_case(case, case.meshes["target_pose_naive"], options, setup)["contacts"]
    assert contacts["pairs_kept_fraction"] < 0.5


def test_target_rest_has_no_shape_error(thin_to_big):
    case, options, setup = thin_to_big
    shape = measure(case.meshes["target_rest"], setup)["shape"]
    assert shape["edge_error_p95_pct"] < 1e-9 and shape["volume_error_max_pct"] < 1e-9


def test_pose_error_only_against_a_ground_truth(contact_free, thin_to_big):
    case, options, setup = contact_free
    assert evaluate_case(case, case.meshes["target_pose_naive"], options, setup)["pose"]["error_max_mm"] == 0.0
    assert evaluate_case(case, case.meshes["source_pose"], options, setup)["pose"]["error_mean_mm"] > 1.0
    case, options, setup = thin_to_big
    assert evaluate_case(case, case.meshes["source_pose"], options, setup)["pose"] is None


def test_quality_report_does_not_depend_on_units(thin_to_big):
    case, options, _ = thin_to_big
    inputs = case_inputs(case)
    V = case.meshes["target_pose_naive"]
    metres = quality_report(inputs, V, options)
    cm = TransferInputs(inputs.source_rest * 100, inputs.source_pose * 100, inputs.target_rest * 100,
                        inputs.faces, inputs.segmentation)
    centimetres = quality_report(cm, V * 100, options)
    for kind in ("non_adjacent", "adjacent_off_seam"):
        assert centimetres["penetration"][kind]["vertices"] == metres["penetration"][kind]["vertices"]
        assert np.isclose(centimetres["penetration"][kind]["max_depth_mm"],
                          100 * metres["penetration"][kind]["max_depth_mm"])
    # The same groups; a vertex as close to two parts (hand_r at the belly-hips seam) may join either.
    cm_groups, m_groups = centimetres["contacts"].pop("groups"), metres["contacts"].pop("groups")
    assert [(g["id"], g["kind"], g["held"]) for g in cm_groups] == [(g["id"], g["kind"], g["held"]) for g in m_groups]
    assert all(abs(a["vertices"] - b["vertices"]) <= 1 for a, b in zip(cm_groups, m_groups))
    assert sum(g["vertices"] for g in cm_groups) == sum(g["vertices"] for g in m_groups)
    assert centimetres["contacts"] == metres["contacts"]
    assert np.isclose(centimetres["shape"]["edge_error_mean_pct"], metres["shape"]["edge_error_mean_pct"])


def test_quality_report_is_fast_on_a_full_body(thin_to_big):
    # CPU time of this process, not wall time: other processes on a loaded machine stretch the wall clock but
    # not the CPU seconds quality_report itself spends (~0.25 s on the 13,718-vertex body, with the default BLAS
    # threads or one: its extra threads add CPU seconds, never hide them). 1 s leaves room for a slower machine
    # and still fails a quality_report that got 5x slower.
    case, options, _ = thin_to_big
    inputs = case_inputs(case)
    start = time.process_time()
    quality_report(inputs, case.meshes["target_pose_naive"], options)
    assert len(inputs.source_rest) > 13000
    assert time.process_time() - start < 1.0
