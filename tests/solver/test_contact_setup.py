"""One contact set-up (solver.terms.contact_setup) for the solver, the contact listing before a solve and the quality
measures: the measures count the contacts the solver holds, those between adjacent parts included when the options
hold them (adjacent_contacts)."""
import pytest

from solver.evaluation.metrics import contact_metrics, metric_setup
from solver.io.cases import case_options
from solver.solve.transfer import list_contact_groups, transfer
from solver_cases import case, inputs

NAME = "arms_down_thin_to_big"  # the left upper arm hangs against the chest: a contact of two adjacent parts


def _groups(groups: list[dict]) -> list[tuple]:
    return [(g["id"], g["kind"], g["held"], g["vertices"]) for g in groups]


@pytest.mark.parametrize("adjacent", [True, False])
def test_the_measures_hold_the_contacts_the_solver_holds(adjacent):
    # one iteration: what a solve holds is set up before it iterates
    options = case_options(case(NAME), adjacent_contacts=adjacent, max_iterations=1, min_iterations=1)
    result = transfer(inputs(NAME), options)
    assert any(g["parts"] == ["chest", "upper_arm_l"] and g["held"] for g in result.contact_groups) == adjacent
    setup = metric_setup(inputs(NAME), options)
    assert len(setup.contacts.pairs) == result.contacts["pairs"]
    assert len(setup.contacts.ground) == result.contacts["ground"]
    assert _groups(contact_metrics(result.vertices, setup)["groups"]) == _groups(result.contact_groups)
    assert _groups(list_contact_groups(inputs(NAME), options)) == _groups(result.contact_groups)
