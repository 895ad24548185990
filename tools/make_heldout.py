"""Generate the held-out benchmark cases under ``bench/heldout/`` from the ``anny`` model.

Usage (needs the optional ``fixtures`` dependencies: ``pip install -e .[fixtures]``)::

    python tools/make_heldout.py                      # every held-out case
    python tools/make_heldout.py heldout_cheek_touch  # only the named cases
    python tools/make_heldout.py --out DIR            # somewhere else

Held-out cases are for checking the solver on bodies and poses it was not tuned on:
they are not service examples (the service lists ``examples/`` only). Everything but
the case table and one pose (the hand on the cheek) comes from ``make_examples``: the
same body model, rig, skinning, tuning, measures, file format and preview, and the same
determinism. See ``bench/heldout/README.md`` for the cases and ``examples/README.md``
for the file format.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_examples as mx  # noqa: E402
from make_examples import (ARMS_DOWN_POSE, Body, CaseSpec, Context, Goal,  # noqa: E402
                           Joint, hinge_axis, mirrored, swing, tune_arms_down,
                           LOW_HIP_BAND, tune_foot_against_leg, tune_hand_on_belly,
                           tune_hands_on_hips, tune_hands_on_hips_low, tune_pose,
                           tune_shoulder_rub)

OUT_DIR = mx.ROOT / "bench" / "heldout"


def body(gender, age, muscle, weight, height, proportions) -> dict:
    """anny phenotype parameters (each 0..1; gender 0 male, age 0.667 = 25 years)."""
    return {"gender": gender, "age": age, "muscle": muscle, "weight": weight,
            "height": height, "proportions": proportions}


# Bodies, none of them one of the bundled examples'.
THIN_TALL_M = body(0.0, 0.62, 0.5, 0.0, 0.65, 0.5)
THIN_F = body(0.9, 0.62, 0.3, 0.05, 0.6, 0.6)
SLIGHT_F = body(1.0, 0.62, 0.2, 0.0, 0.35, 0.3)
LEAN_M = body(0.2, 0.65, 0.5, 0.0, 0.6, 0.4)
OLD_BIG_F = body(1.0, 0.95, 0.1, 1.0, 0.45, 0.4)
OLD_BIG_M = body(0.15, 0.9, 0.15, 1.0, 0.45, 0.3)
HEAVY_MIXED = body(0.5, 0.8, 0.9, 1.0, 0.35, 0.6)
BIG_STRONG_M = body(0.1, 0.7, 0.7, 0.95, 0.55, 0.7)
BEANPOLE = body(0.35, 0.6, 0.3, 0.0, 0.8, 0.8)
SHORT_HEAVY_F = body(0.9, 0.9, 0.25, 0.85, 0.1, 0.2)
SHORT_F = body(0.7, 0.8, 0.4, 0.6, 0.15, 0.4)
TALL_ATHLETIC_M = body(0.05, 0.65, 0.8, 0.4, 0.7, 0.6)
HEAVY_OLD_M = body(0.3, 0.85, 0.4, 1.0, 0.45, 0.5)
THIN_TALL_F = body(0.95, 0.6, 0.35, 0.0, 0.65, 0.6)
AVERAGE_M = body(0.0, 0.8, 0.55, 0.55, 0.5, 0.5)
CHUBBY_CHILD = body(0.5, 0.42, 0.3, 0.75, 0.4, 0.5)

# Arms raised to about the horizontal (the A-pose's arms are ~45 deg below it), the
# forearms (bent forward at rest) reaching forward, elbows a little more bent; legs
# slightly apart, torso twisted, head bent forward and tilted: no contact.
ARMS_RAISED_POSE = {
    **mirrored({"upperarm01.L": [0.0, 0.0, 55.0], "lowerarm01.L": [-20.0, 0.0, 0.0],
                "upperleg01.L": [0.0, 0.0, 4.0]}),
    "spine03": [0.0, 8.0, 0.0], "neck01": [6.0, 0.0, 5.0],
}


def tune_hand_on_cheek(ctx: Context, body: Body, pose: dict) -> dict:
    """Left palm on the left cheek, the elbow down in front of the chest.

    Start: upper arm swung forward and down, a little across; elbow flexed 135 deg so
    the forearm rises to the face. Tuned: shoulder (3 dof), elbow (hinge), wrist
    (3 dof). The target is the skin of the head facing left-front between 1.5 and 6 cm
    below the left eye's centre (below the eyeball, above the jaw line)."""
    elbow = hinge_axis(ctx, body, "lowerarm01.L", "wrist.L", [0.0, 0.0, 1.0])
    start = swing(ctx, body, "upperarm01.L", "lowerarm01.L", [-0.1, -0.45, 0.89])
    joints = [Joint("upperarm01.L", start.tolist()),
              Joint("lowerarm01.L", 135.0, axis=elbow),
              Joint("wrist.L", [0.0, 0.0, 0.0])]
    eye = ctx.head(body, "eye.L")
    cheek = ctx.facing(body, ("head",), [0.8, 0.0, 0.6], 0.6,
                       where=lambda v: (v[:, 1] < eye[1] - 0.015) & (v[:, 1] > eye[1] - 0.06)
                       & (v[:, 0] > 0.01))
    arm = ctx.part("forearm_l", "hand_l")
    obstacles = ctx.part("head", "neck", "chest", "belly", "upper_arm_r")
    goals = [Goal(ctx.palm(body, "L"), cheek, gap=0.002, k=40)]
    return tune_pose(ctx.model, body, ctx.faces, pose, joints, goals, movers=arm,
                     obstacles=obstacles, steps=300, lr=1.0)


def tune_tree_pose(ctx: Context, body: Body, pose: dict) -> dict:
    """Standing on the right leg, the left sole against the inner right calf
    (``tune_foot_against_leg``), then the left palm on the left hip (``tune_hands_on_hips``,
    left arm only, ``LOW_HIP_BAND``): two contact chains, one through the legs, one
    through the arm, meeting at the hips."""
    legs = tune_foot_against_leg(ctx, body, pose)
    return tune_hands_on_hips(ctx, body, legs, mirror=False, band=LOW_HIP_BAND)


def heldout_specs() -> list[CaseSpec]:
    """The held-out cases."""
    return [
        CaseSpec(
            name="heldout_hand_on_belly_thin_to_big",
            description="Left palm on a thin man's flat belly, to an old woman with a big "
                        "soft belly: the naive target's hand and forearm sink into her "
                        "belly, and the hand must slide out over a much bigger belly.",
            source=LEAN_M, target=OLD_BIG_F, pose={},
            pose_description="as the bundled hand_on_belly (left arm down and in, elbow "
                             "~90 deg, palm tuned onto the belly beside the navel), tuned "
                             "on the thin source",
            intended_contacts=[["hand_l", "belly"]],
            tune=tune_hand_on_belly),
        CaseSpec(
            name="heldout_hands_on_hips_thin_to_big",
            description="Both hands on the hips, thin young woman to an old heavy man of "
                        "low muscle: the naive target's hands sink into his hips and belly.",
            source=THIN_F, target=OLD_BIG_M, pose={},
            pose_description="as the bundled hands_on_hips_big_to_thin (palms aimed 2 cm "
                             "lower), tuned on the thin source; legs in the rest pose",
            intended_contacts=[["hand_l", "hips"], ["hand_r", "hips"]],
            tune=tune_hands_on_hips_low),
        CaseSpec(
            name="heldout_hands_on_hips_heavy_to_thin",
            description="Both hands on the hips, heavy very muscular body of mixed gender "
                        "to a tall thin man: the naive target's hands float off his narrow "
                        "hips. The source's inner thighs do not touch at rest (anny's "
                        "thighs meet at rest only for very muscular heavy males).",
            source=HEAVY_MIXED, target=THIN_TALL_M, pose={},
            pose_description="as the bundled hands_on_hips_big_to_thin (palms aimed 2 cm "
                             "lower), tuned on the heavy source; legs in the rest pose",
            intended_contacts=[["hand_l", "hips"], ["hand_r", "hips"]],
            tune=tune_hands_on_hips_low),
        CaseSpec(
            name="heldout_arms_down_thin_to_big",
            description="Arms hanging 1 cm from the body and legs together, slight short "
                        "woman to a tall big heavy muscular man: the naive target's arms "
                        "sink into his torso and his thighs into each other.",
            source=SLIGHT_F, target=BIG_STRONG_M, pose=ARMS_DOWN_POSE,
            pose_description="as the bundled arms_down_thin_to_big (arms lowered until 1 cm "
                             "from the hips, belly or thighs, tuned on the source; elbows "
                             "8 deg; legs adducted 8.5 deg)",
            tune=tune_arms_down),
        CaseSpec(
            name="heldout_arms_raised_contact_free",
            description="Arms raised to shoulder height, reaching out and forward, torso "
                        "twisted, head tilted, legs slightly apart; very tall thin body to a "
                        "very short "
                        "heavy old woman; no contact or collision, so the naive transfer "
                        "is the ground truth.",
            source=BEANPOLE, target=SHORT_HEAVY_F, pose=ARMS_RAISED_POSE,
            pose_description="upper arms raised 55 deg from the A-pose (about horizontal), "
                             "elbows 20 deg (the rest forearms already bend forward), "
                             "hips abducted 4 deg, spine twisted 8 deg, neck bent 6 deg "
                             "forward and 5 deg sideways (not tuned)",
            naive_is_ground_truth=True),
        CaseSpec(
            name="heldout_shoulder_rub_short_to_tall",
            description="Left hand rubbing the right shoulder, arm across the chest; very "
                        "short woman to a very tall athletic man.",
            source=SHORT_F, target=TALL_ATHLETIC_M, pose={},
            pose_description="as the bundled shoulder_rub cases (left upper arm forward "
                             "and across, elbow ~110 deg, palm tuned onto the top-front of "
                             "the right shoulder), tuned on the short source",
            intended_contacts=[["hand_l", "upper_arm_r"]],
            tune=tune_shoulder_rub),
        CaseSpec(
            name="heldout_foot_against_leg_heavy_to_thin",
            description="Standing on the right leg, left sole against the inner right calf; "
                        "heavy old man to a thin tall woman: the naive target's foot floats "
                        "off her thin calf.",
            source=HEAVY_OLD_M, target=THIN_TALL_F, pose={},
            pose_description="as the bundled foot_against_leg (left hip flexed, abducted "
                             "and turned out, knee flexed ~100 deg, sole tuned onto the "
                             "inner right calf), tuned on the heavy source",
            intended_contacts=[["foot_l", "shin_r"]],
            tune=tune_foot_against_leg),
        CaseSpec(
            name="heldout_cheek_touch",
            description="Left palm on the left cheek, elbow down in front of the chest; "
                        "average man to a chubby child with a proportionally big head and "
                        "short arms: the naive target's hand sinks into the cheek and the "
                        "forearm into the chest.",
            source=AVERAGE_M, target=CHUBBY_CHILD, pose={},
            pose_description="left upper arm forward and down, elbow ~135 deg at the start, "
                             "palm tuned onto the left cheek; the rest in the A-pose",
            intended_contacts=[["hand_l", "head"]],
            tune=tune_hand_on_cheek),
        CaseSpec(
            name="heldout_tree_pose_heavy_to_tall",
            description="Standing on the right leg with the left sole against the inner "
                        "right calf and the left hand on the hip; short heavy old woman to "
                        "a very tall thin body: the naive target's foot floats off the thin "
                        "calf and the hand off the narrow hip.",
            source=SHORT_HEAVY_F, target=BEANPOLE, pose={},
            pose_description="the foot as in the bundled foot_against_leg, then the left "
                             "palm on the hip as in hand_on_hip_free_arm (the right arm in "
                             "the A-pose), both tuned on the heavy source",
            intended_contacts=[["foot_l", "shin_r"], ["hand_l", "hips"]],
            tune=tune_tree_pose),
    ]


README_HEAD = """# Held-out benchmark cases

Cases for checking the solver on bodies and poses it was **not** tuned on: every body
here differs from the bundled examples' bodies, poses are reused from `examples/` with
other bodies, and three poses are new (arms raised, hand on the cheek, a foot on the
other calf with a hand on the hip). They are not
service examples. Run the benchmark on them with `python -m bench.run --root
bench/heldout`.

Made by `tools/make_heldout.py`, which reuses `tools/make_examples.py` (same body model,
rig, skinning, pose tuning, measures, file format and previews; see
`examples/README.md` for the format and the method) with its own case table. Do not
edit by hand; regenerate with

```
pip install -e .[fixtures]
python tools/make_heldout.py            # all cases (~3 min on a 2-core CPU)
python tools/make_heldout.py NAME ...   # some cases; this README is rewritten from
                                        # every case.json present
```

Deterministic, as the examples are. Load a case with `solver.io.cases.load_case(path)`.

## Cases
"""


def main(argv=None) -> None:
    mx.main(argv, specs=heldout_specs, out=OUT_DIR, readme_head=README_HEAD,
            description=__doc__)


if __name__ == "__main__":
    main()
