"""The temporal filter keeps a brief held contact (issue 32 item 2).

examples/sequences/walk_brushing_thin_to_big (tools/make_brushing_walk.py): the walk thin onto big with its arms
turned in, the right hand brushing the right thigh over frames 14-16. Filtered alone (2 Hz, of the offsets) the
hand left the bigger thigh: 17-20 % of the brush's pairs kept, 98 % in the raw solve. With the held contacts put
back (solver.sequence.solve.hold_contacts) the delivered frames keep what the raw solve kept, as smooth.
"""
import numpy as np

from sequence_helpers import bundled, bundled_template
from solver.sequence.metrics import frame_quality
from solver.sequence.solve import SequenceOptions, finish_frames, retarget_sequence, second_difference, sequence_template

CASE = "walk_brushing_thin_to_big"
CLIP = slice(11, 19)  # the right hand's swing past its thigh


def test_a_hand_brushing_a_thigh_keeps_its_pairs_through_the_filter():
    case = bundled(CASE)
    frames = case.frames[CLIP]
    template = bundled_template(CASE, max_iterations=60)
    result = retarget_sequence(template, frames, SequenceOptions(), fps=case.fps)
    tp = sequence_template(template, result.ground)
    unheld = finish_frames(result.raw, frames, result.pinned, result.fps,
                           SequenceOptions(hold_contacts=False), tp)
    options = tp.options.model_copy(update={"resolve_penetrations": True})

    def quality(V):
        return frame_quality(case.source_rest, case.target_rest, case.faces, case.segmentation, frames, V, options)
    raw, held, filtered = quality(result.raw), quality(result.frames), quality(unheld)
    brush = [k for k, q in enumerate(raw) if q["held_pairs"] > 100]  # the hand's pairs, beside a forearm's few
    assert len(brush) >= 2
    for k in brush:
        assert raw[k]["contacts_kept_fraction"] >= 0.95
        assert filtered[k]["contacts_kept_fraction"] < 0.5  # what the filter alone leaves
        assert held[k]["contacts_kept_fraction"] >= raw[k]["contacts_kept_fraction"] - 0.02
    assert all(q["penetration_max_depth_mm"] <= 1.0 for q in held)
    # as smooth as the filter alone, smoother than the raw solve
    assert second_difference(result.frames) <= 1.1 * second_difference(unheld)
    assert second_difference(result.frames) < second_difference(result.raw)
