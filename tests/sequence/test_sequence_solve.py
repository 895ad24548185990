"""Sequences through the solver: warm starts beat cold ones, pinned feet hold, the filter smooths."""
import numpy as np
import pytest

from sequence_helpers import SWAY, bundled, bundled_template, walk, walk_template
from solver.sequence.solve import (SequenceOptions, carry_forward, chunk_plan, lowpass, pin_drift, retarget_sequence,
                             seam_weights, second_difference, sequence_ground, sequence_template, solve_frames)
from solver.solve.transfer import solve_pose

UP = np.array([0.0, 1.0, 0.0])


def test_carry_forward_follows_each_part_rigidly():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1], 50)
    prev_src = rng.normal(size=(100, 3))
    prev_res = prev_src + 0.05 * rng.normal(size=(100, 3))
    angle = 0.4
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    src = prev_src.copy()
    src[50:] = prev_src[50:] @ R.T + [1.0, 2.0, 3.0]  # part 1 moves rigidly, part 0 stays
    start = carry_forward(prev_res, prev_src, src, labels, 2)
    assert np.allclose(start[:50], prev_res[:50])
    assert np.allclose(start[50:], prev_res[50:] @ R.T + [1.0, 2.0, 3.0])


def test_chunk_plan_depends_on_frames_only():
    seq = SequenceOptions(chunk_frames=16, chunk_overlap=4)
    plan = chunk_plan(40, seq)
    assert [(c.first, c.start, c.stop) for c in plan] == [(0, 0, 16), (12, 16, 32), (28, 32, 40)]
    assert len(chunk_plan(40, SequenceOptions(chunk_frames=0))) == 1


def test_lowpass_is_zero_phase_and_removes_jitter():
    t = np.arange(60) / 30.0
    smooth = np.stack([np.sin(2 * np.pi * 0.8 * t), t], axis=1)[:, None, :]  # slow motion and a ramp
    jitter = 0.01 * np.random.default_rng(1).normal(size=smooth.shape)
    out = lowpass(smooth + jitter, 30.0, 6.0)
    noisy = second_difference(smooth + jitter)
    assert second_difference(out) < 0.6 * noisy and abs(second_difference(out) - second_difference(smooth)) < 0.1 * noisy
    assert np.sqrt(((out - smooth) ** 2).mean()) < 0.5 * 0.01  # the jitter is mostly gone
    assert np.abs(out - smooth)[2:-2].max() < 0.015  # no lag (one frame would be 0.17): the slow motion and the ramp pass in place


def test_warm_start_costs_fewer_iterations_than_cold():
    c = walk()
    tp = sequence_template(walk_template(), sequence_ground(c.frames, walk_template().options))
    labels, k = tp.segmentation.labels, tp.segmentation.n_parts
    first = solve_pose(tp, c.frames[0])
    cold = solve_pose(tp, c.frames[1])
    start = carry_forward(first.vertices, c.frames[0], c.frames[1], labels, k, seam_weights(tp.faces, labels, k))
    warm = solve_pose(tp, c.frames[1], start=start)
    e_cold, e_warm = np.array(cold.energy["total"]), np.array(warm.energy["total"])
    # the warm start is where the cold one gets after most of its iterations, and ends lower
    assert e_warm[0] < 0.25 * e_cold[0]
    assert np.argmax(e_warm <= e_cold[-1]) <= 3 and e_warm[-1] < e_cold[-1]
    # seams: turning each part's offset with its own rotation alone would leave a step at every seam
    hard = solve_pose(tp, c.frames[1], start=carry_forward(first.vertices, c.frames[0], c.frames[1], labels, k))
    assert hard.energy["total"][0] > 2 * e_warm[0]


@pytest.fixture(scope="module")
def short_walk():
    c = walk()
    seq = SequenceOptions(warm_max_iterations=2, warm_min_iterations=1, chunk_frames=0)
    return c.frames[:7], retarget_sequence(walk_template(), c.frames[:7], seq, fps=c.fps)


def test_pinned_feet_do_not_slide(short_walk):
    frames, result = short_walk
    assert result.pinned[1:].sum(axis=1).min() > 100  # the stance foot's sole, every frame after the first
    assert not result.pinned[0].any()
    assert pin_drift(result.frames, result.pinned, UP).max() < 5e-3  # < 5 mm after filtering and the lock
    assert pin_drift(frames, result.pinned, UP).max() < 1e-3  # (the source's own feet are planted)
    rep = result.report()
    assert rep["iterations_per_frame"]["warm_mean"] <= 2 and rep["iterations_per_frame"]["cold_mean"] == 6
    assert [r.warm for r in result.reports] == [False] + [True] * 6


def test_filter_smooths_and_can_be_switched_off(short_walk):
    frames, result = short_walk
    assert second_difference(result.frames) <= 1.2 * second_difference(frames)
    assert second_difference(result.frames) < second_difference(result.raw)
    seq = SequenceOptions(filter=False, lock_pins=False)
    from solver.sequence.solve import smooth_frames
    assert np.array_equal(smooth_frames(result.raw, frames, result.pinned, 30.0, seq, 0.05), result.raw)


def test_solve_frames_needs_one_ground():
    with pytest.raises(ValueError, match="one ground"):
        solve_frames(walk_template(), walk().frames[:2])


def test_delivered_frames_have_nothing_inside_anything(short_walk):
    """The filter moves vertices after every frame was resolved; resolve_frames (the last step of the
    delivered frames) pushes what it moved inside another part or below the ground out again."""
    from solver.sequence.solve import resolve_frames, sequence_template
    from solver.sequence.metrics import frame_quality
    frames, result = short_walk
    c = walk()
    # what a filter does to a planted foot, made certain: the whole body 3 mm lower, its soles in the ground
    dragged = result.frames - np.array([0.0, 0.003, 0.0])
    resolved = resolve_frames(sequence_template(walk_template(), result.ground), frames, dragged)
    before = frame_quality(c.source_rest, c.target_rest, c.faces, c.segmentation, frames, dragged, result.options)
    after = frame_quality(c.source_rest, c.target_rest, c.faces, c.segmentation, frames, resolved, result.options)
    assert sum(f["below_ground_vertices"] + f["penetrating_vertices"] for f in before) > 0
    for f in after:
        assert f["penetrating_vertices"] == 0 and f["adjacent_off_seam_vertices"] == 0
        assert f["below_ground_vertices"] == 0
    moved = np.linalg.norm(resolved - dragged, axis=2)
    assert moved.max() < 0.01  # the soles pushed back up, around them a fading dent, nothing else
    assert np.all(moved[:, c.source_rest[:, 1] > 0.3] == 0)


def test_damped_translation_keeps_the_raw_frames_smooth():
    """Hands on hips, feet planted: undamped, the root translation of every frame overshot from one iteration
    to the next and each frame stopped at another phase of it, the whole body jumping by millimetres."""
    c = bundled(SWAY)
    template = bundled_template(SWAY, max_iterations=30, min_iterations=10)  # the preset's: a converged first frame
    tp = sequence_template(template, sequence_ground(c.frames, template.options))
    frames = c.frames[:8]
    raw = {d: solve_frames(tp, frames, SequenceOptions(translation_damping=d)).vertices for d in (0.0, 1.0)}
    source = second_difference(frames)
    print({d: second_difference(v) / source for d, v in raw.items()})
    assert second_difference(raw[1.0]) < 0.5 * second_difference(raw[0.0])
