"""Contact groups on real bodies: kinds, ids, what is held, and what choosing them changes."""
import numpy as np
import pytest

from solver.io.cases import case_options
from solver.errors import InputError
from solver.evaluation.metrics import metric_setup
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import list_contact_groups, transfer
from solver.terms.contact_groups import choose_groups, group_contacts, morphology_pairs
from solver_cases import case, inputs, solved

HEAVY = "hands_on_hips_big_to_thin"  # a heavy source whose inner thighs touch in its own rest pose


def groups(name, **overrides):
    return {g["id"]: g for g in list_contact_groups(inputs(name), case_options(case(name), **overrides))}


def test_thighs_touching_at_rest_are_a_morphology_contact():
    """The heavy source's thighs touch in source_rest already: their contact is its shape's, not held; the
    hands on the hips are pose contacts, held; the soles are ground contacts."""
    found = groups(HEAVY)
    thighs = [g for g in found.values() if g["parts"] == ["thigh_l", "thigh_r"]]
    assert thighs and all(g["kind"] == "morphology" and not g["held"] for g in thighs)
    assert found["hand_l~hips:0"]["kind"] == "pose" and found["hand_l~hips:0"]["held"]
    assert found["foot_l~ground:0"]["kind"] == "ground" and found["foot_l~ground:0"]["held"]
    # the paper holds every contact
    kept = groups(HEAVY, morphology_contacts="keep")
    assert all(kept[g["id"]]["held"] for g in thighs)


def test_standing_thighs_of_a_heavy_source_are_a_girth_contact():
    """arms_down_big_to_thin's heavy source stands with its thighs touching, apart in its A-pose rest: the thin
    target's thighs there are thinner by more than the gap the pose closed, so the contact is its girth's, not
    held (holding it pulled the thin legs together: stance 0.79 of the naive's). Without the target (the source
    standing in for it) nothing tells it from a pose contact; the paper's preset holds it."""
    thighs = groups("arms_down_big_to_thin")["thigh_l~thigh_r:0"]
    assert thighs["kind"] == "morphology" and not thighs["held"] and thighs["vertices"] > 20
    assert groups("arms_down_big_to_thin", morphology_contacts="keep")["thigh_l~thigh_r:0"]["held"]
    no_target = inputs("arms_down_big_to_thin")
    no_target = TransferInputs(no_target.source_rest, no_target.source_pose, no_target.source_rest,
                               no_target.faces, no_target.segmentation)
    listed = {g["id"]: g for g in list_contact_groups(no_target, case_options(case("arms_down_big_to_thin")))}
    assert listed["thigh_l~thigh_r:0"]["kind"] == "pose" and listed["thigh_l~thigh_r:0"]["held"]


def test_reaches_onto_a_thinner_target_stay_pose_contacts():
    """A hand and a forearm on a heavy source's belly, onto a thinner target: the pose brought them 12 to 24 %
    of the height, the target is a few cm thinner there: held."""
    found = groups("hand_on_belly")
    assert all(found[i]["kind"] == "pose" and found[i]["held"] for i in ("belly~hand_l:0", "belly~forearm_l:0"))


def test_a_thin_source_has_no_morphology_contact():
    assert not [g for g in groups("hands_on_hips_thin_to_big").values() if g["kind"] == "morphology"]


def test_groups_are_named_and_chosen_by_id_or_part_pair():
    by_pair = groups("hand_on_belly", contacts={"drop": ["hand_l~belly"]})
    assert not by_pair["belly~hand_l:0"]["held"] and by_pair["belly~forearm_l:0"]["held"]
    by_id = groups("hand_on_belly", contacts={"drop": ["belly~forearm_l:0", "foot_l~ground"]})
    assert not by_id["belly~forearm_l:0"]["held"] and not by_id["foot_l~ground:0"]["held"]
    assert by_id["belly~hand_l:0"]["held"]
    # a group's vertices and centroid are where the contact is: the palm on the belly, in front of the body
    hand = by_id["belly~hand_l:0"]
    assert hand["vertices"] > 20 and hand["centroid"][2] > inputs("hand_on_belly").source_pose[:, 2].mean()


@pytest.mark.parametrize("choice, field, name", [
    ({"drop": ["hand_l~moon"]}, "options.contacts.drop", "hand_l~moon"),
    ({"keep": ["belly~hand_l:7"]}, "options.contacts.keep", "belly~hand_l:7"),
])
def test_an_unknown_group_is_refused_by_name(choice, field, name):
    with pytest.raises(InputError) as err:
        groups("hand_on_belly", contacts=choice)
    assert err.value.source == field and name in err.value.reason and "belly~hand_l:0" in err.value.reason


def test_a_group_in_both_lists_is_refused():
    with pytest.raises(InputError, match="both dropped and kept"):
        groups("hand_on_belly", contacts={"drop": ["belly~hand_l"], "keep": ["belly~hand_l:0"]})


def test_a_pair_touching_by_its_shape_and_by_the_pose_has_one_id_per_patch():
    """The heavy source's thighs as if the pose had also closed them below where they touch at rest (a heavy
    body crossing its knees): the pair has a morphology patch and a pose patch, each its own id, and dropping or
    keeping one by id leaves the other as it was."""
    setup = metric_setup(inputs(HEAVY), case_options(case(HEAVY)))
    source_rest, contacts, seg = inputs(HEAVY).source_rest, setup.recorded, setup.segmentation
    morphology = morphology_pairs(contacts, source_rest, setup.geo, seg.labels, setup.t)
    vertex = contacts.pairs[:, 0]
    parts = {seg.parts.index("thigh_l"), seg.parts.index("thigh_r")}
    thighs = np.isin(seg.labels[vertex], list(parts)) & np.isin(seg.labels[contacts.faces[:, 0]], list(parts))
    assert thighs.sum() > 20 and morphology[thighs].all()
    low = thighs & (source_rest[vertex, 1] < np.median(source_rest[vertex[thighs], 1]))
    found = group_contacts(contacts, morphology & ~low, setup.faces, seg)
    pair = [g for g in found if g.parts == ("thigh_l", "thigh_r")]
    assert {g.kind for g in pair} == {"pose", "morphology"}
    assert len({g.id for g in found}) == len(found)
    pose = next(g for g in pair if g.kind == "pose")
    dropped = {g.id: g.held for g in choose_groups(found, [pose.id], [])}
    assert not dropped[pose.id] and all(dropped[g.id] == g.held for g in found if g.id != pose.id)


def test_a_graze_is_not_held_unless_kept():
    """Arms hanging 1 cm from the big body: one vertex comes within t of the belly, a graze."""
    found = groups("arms_down_big_to_thin")
    assert found["belly~upper_arm_l:0"]["vertices"] < 5 and not found["belly~upper_arm_l:0"]["held"]
    assert groups("arms_down_big_to_thin", contacts={"keep": ["belly~upper_arm_l"]})["belly~upper_arm_l:0"]["held"]


def test_dropping_a_group_releases_it_in_a_warm_re_solve():
    """Re-solved from the default result with the palm's group dropped: its pairs are not held, the palm
    leaves the belly, the forearm's group is still held and kept, and nothing is inside anything."""
    name = "hand_on_belly"
    cold = solved(name)
    options = case_options(case(name), contacts={"drop": ["belly~hand_l:0"]})
    warm = transfer(inputs(name), options, start=cold.vertices)
    report = {g["id"]: g for g in warm.report()["contact_groups"]}
    assert not report["belly~hand_l:0"]["held"] and report["belly~forearm_l:0"]["held"]
    assert warm.contacts["pairs"] == report["belly~forearm_l:0"]["vertices"]
    assert warm.iterations <= options.restart_max_iterations < cold.iterations
    setup = metric_setup(inputs(name), options)
    palm = next(g for g in setup.groups if g.id == "belly~hand_l:0")
    # relative to the hips: the shape step keeps the mesh's centroid, so a hand swinging out shifts the rest
    shift = warm.vertices - cold.vertices
    hips = setup.labels == setup.parts.index("hips")
    moved = np.linalg.norm(shift - np.median(shift[hips], axis=0), axis=1)
    palm_vertices = setup.recorded.pairs[palm.pairs, 0]
    legs = np.isin(setup.labels, [setup.parts.index(p) for p in ("thigh_l", "shin_l", "foot_l", "thigh_r", "shin_r",
                                                                  "foot_r")])
    assert np.median(moved[palm_vertices]) > 2 * setup.t and np.median(moved[legs]) < setup.t / 2
    assert report["belly~hand_l:0"]["kept_fraction"] < 0.5
    assert warm.penetrations["vertices_inside_other_parts"] == 0
