"""The default preset against the paper preset on one quick case: the same quality, or better.

Stated tolerances (issue: "equal or better quality"): contacts and ground contacts
kept agree within 5 points; both presets move the shape towards the target
(edge error below the untouched source's) and keep part volumes within 2 %; the
default has no more penetrating vertices and no larger edge or volume error than
the paper's own settings. (They do not agree on shape: here the paper preset
closes 38 % of the source's edge-length gap in 500 iterations, the default 88 %.)
"""
import pytest

from solver.io.cases import case_options
from solver.evaluation.metrics import evaluate_case, metric_setup
from solver_cases import case, inputs, solved

NAME = "shoulder_rub_medium"  # a hand on the opposite shoulder; the paper preset's 500 iterations take ~30 s


@pytest.fixture(scope="module")
def reports():
    c = case(NAME)
    options = case_options(c)
    setup = metric_setup(inputs(NAME), options)
    return {name: evaluate_case(c, V, options, setup) for name, V in (
        ("default", solved(NAME).vertices), ("paper", solved(NAME, "paper").vertices),
        ("source", c.meshes["source_pose"]))}


def _inside(report):
    p = report["penetration"]
    return p["non_adjacent"]["vertices"] + p["adjacent_off_seam"]["vertices"] + p["below_ground"]["vertices"]


def test_presets_keep_the_same_contacts(reports):
    d, p = reports["default"]["contacts"], reports["paper"]["contacts"]
    assert d["pairs"] > 0
    assert abs(d["pairs_kept_fraction"] - p["pairs_kept_fraction"]) <= 0.05
    assert abs(d["ground_kept_fraction"] - p["ground_kept_fraction"]) <= 0.05


def test_both_presets_reach_the_target_shape(reports):
    gap = reports["source"]["shape"]["edge_error_mean_pct"]
    for preset in ("default", "paper"):
        shape = reports[preset]["shape"]
        assert shape["edge_error_mean_pct"] < gap, preset
        assert shape["volume_error_mean_pct"] < 2.0, preset


def test_default_is_no_worse_than_paper(reports):
    d, p = reports["default"], reports["paper"]
    assert _inside(d) <= _inside(p)
    assert d["shape"]["edge_error_mean_pct"] <= p["shape"]["edge_error_mean_pct"]
    assert d["shape"]["volume_error_mean_pct"] <= p["shape"]["volume_error_mean_pct"]
