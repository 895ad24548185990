"""The last step of a sequence on filtered frames whose hand the filter sank into the fold of a big belly over the
hip (issue 27: nothing more than 1 mm inside another part).

data/studio_filtered_60fps.npz holds frames 20, 22 and 24 of the bundled studio animation thin onto big
(examples/studio/hand_on_hip_knee_bend, sampled at 60 fps) as the temporal filter delivered them to
solver.sequence.solve.resolve_frames: the right hand 15-21 mm inside hips and belly. Pushed out of one surface at
a time, its vertices went from the hip into the overhanging belly and back, round after round, and 1.3-1.4 mm
were left inside on frames 22 and 24.
"""
import numpy as np

from service_helpers import REPO
from solver.evaluation.metrics import contact_metrics, metric_setup, penetration_metrics
from solver.io.meshes import read_mesh
from solver.io.skinning import animated_source
from solver.io.transfer_inputs import validate_inputs
from solver.options import TransferOptions
from solver.sequence.solve import resolve_frames, sequence_ground, sequence_template
from solver.solve.transfer import prepare_template

STUDIO = REPO / "examples" / "studio" / "hand_on_hip_knee_bend"
SAVED = REPO / "tests" / "sequence" / "data" / "studio_filtered_60fps.npz"


def test_a_hand_filtered_into_the_fold_of_belly_and_hip_comes_out_within_1_mm():
    saved = np.load(SAVED)
    src = animated_source((STUDIO / "character.glb").read_bytes(), "character.glb", float(saved["fps"]))
    target = src.skinned.weld.welded(read_mesh(STUDIO / "target.glb")[0])  # seam-split like the character
    options = TransferOptions(ground=sequence_ground(src.frames.frames, TransferOptions()))
    template = sequence_template(prepare_template(src.rest, target, src.faces, src.segmentation, options),
                                 float(options.ground))
    poses = src.frames.frames[saved["frames"]]
    filtered = saved["filtered"].astype(np.float64)
    resolved = resolve_frames(template, poses, filtered)
    for pose, before, after in zip(poses, filtered, resolved):
        inputs = validate_inputs({"source_rest": (src.rest, src.faces), "source_pose": (pose, src.faces),
                                  "target_rest": (target, src.faces)}, src.segmentation.to_json())
        setup = metric_setup(inputs, options)
        assert penetration_metrics(before, setup)["non_adjacent"]["max_depth_mm"] > 10  # what the filter left
        inside = penetration_metrics(after, setup)
        assert inside["non_adjacent"]["max_depth_mm"] <= 1.0
        assert inside["adjacent_off_seam"]["vertices"] == 0 and inside["below_ground"]["vertices"] == 0
        # the hand comes out onto the hip, not off it: a dent 15-20 mm deep takes a few pairs past 2t, no more
        kept, was = contact_metrics(after, setup), contact_metrics(before, setup)
        assert kept["pairs_kept"] >= was["pairs_kept"] - 0.1 * was["pairs"]

