"""The joint naming schemes of the field's skeletons, each mapped to the solver's parts: a skinned character from
Mixamo, Unreal, Rigify, SMPL/SMPL-X, Character Creator or anny needs no hand-written joint -> part map.

Each scheme names the joints that start a body segment (Mixamo's ``LeftArm`` starts the upper arm); every other
joint (fingers, toes, twist and end bones, eyes) takes the part of its nearest named ancestor
(solver.io.skinning.joint_part_map). A scheme is recognised when it names the hips, both thighs and both upper
arms; ``recognised_joint_parts`` picks the scheme that names the most joints of the skeleton.
"""
import re

# the parts every scheme maps to are the bundled examples' 17 (examples/*/segmentation.json); these it must name
ESSENTIAL = ("hips", "thigh_l", "thigh_r", "upper_arm_l", "upper_arm_r")

_L, _R = r"(?P<side>Left|Right)", r"(?P<side>[LR])"
# scheme: [(full-match pattern on the name less any namespace 'ns:', part with {s} for the side)]
SCHEMES: dict[str, list[tuple[str, str]]] = {
    "mixamo": [(r"Hips", "hips"), (r"Spine", "belly"), (r"Spine[12]", "chest"), (r"Neck\d*", "neck"),
               (r"Head", "head"), (_L + r"Shoulder", "chest"), (_L + r"Arm", "upper_arm_{s}"),
               (_L + r"ForeArm", "forearm_{s}"), (_L + r"Hand", "hand_{s}"), (_L + r"UpLeg", "thigh_{s}"),
               (_L + r"Leg", "shin_{s}"), (_L + r"Foot", "foot_{s}")],
    "unreal": [(r"root", "hips"), (r"pelvis", "hips"), (r"spine_01", "belly"), (r"spine_0[2-5]", "chest"),
               (r"neck_0\d", "neck"), (r"head", "head"), (r"clavicle_(?P<side>[lr])", "chest"),
               (r"upperarm_(?P<side>[lr])", "upper_arm_{s}"), (r"lowerarm_(?P<side>[lr])", "forearm_{s}"),
               (r"hand_(?P<side>[lr])", "hand_{s}"), (r"thigh_(?P<side>[lr])", "thigh_{s}"),
               (r"calf_(?P<side>[lr])", "shin_{s}"), (r"foot_(?P<side>[lr])", "foot_{s}")],
    "rigify": [(r"DEF-spine", "hips"), (r"DEF-pelvis\.(?P<side>[LR])", "hips"), (r"DEF-spine\.001", "belly"),
               (r"DEF-spine\.00[23]", "chest"), (r"DEF-spine\.00[45]", "neck"), (r"DEF-spine\.006", "head"),
               (r"DEF-(shoulder|breast)\.(?P<side>[LR])", "chest"),
               (r"DEF-upper_arm\.(?P<side>[LR])(\.\d+)?", "upper_arm_{s}"),
               (r"DEF-forearm\.(?P<side>[LR])(\.\d+)?", "forearm_{s}"),
               (r"DEF-(hand|palm\.\d+|thumb\.\d+|f_\w+\.\d+)\.(?P<side>[LR])", "hand_{s}"),
               (r"DEF-thigh\.(?P<side>[LR])(\.\d+)?", "thigh_{s}"), (r"DEF-shin\.(?P<side>[LR])(\.\d+)?", "shin_{s}"),
               (r"DEF-(foot|toe)\.(?P<side>[LR])", "foot_{s}")],
    "smpl": [(r"(m_avg_|f_avg_)?[Pp]elvis", "hips"), (r"(m_avg_|f_avg_)?[Ss]pine1", "belly"),
             (r"(m_avg_|f_avg_)?[Ss]pine[23]", "chest"), (r"(m_avg_|f_avg_)?[Nn]eck", "neck"),
             (r"(m_avg_|f_avg_)?[Hh]ead", "head"),
             (r"(?P<side>left|right)_collar|(m_avg_|f_avg_)?(?P<side2>[LR])_Collar", "chest"),
             (r"(?P<side>left|right)_shoulder|(m_avg_|f_avg_)?(?P<side2>[LR])_Shoulder", "upper_arm_{s}"),
             (r"(?P<side>left|right)_elbow|(m_avg_|f_avg_)?(?P<side2>[LR])_Elbow", "forearm_{s}"),
             (r"(?P<side>left|right)_wrist|(m_avg_|f_avg_)?(?P<side2>[LR])_Wrist", "hand_{s}"),
             (r"(?P<side>left|right)_hip|(m_avg_|f_avg_)?(?P<side2>[LR])_Hip", "thigh_{s}"),
             (r"(?P<side>left|right)_knee|(m_avg_|f_avg_)?(?P<side2>[LR])_Knee", "shin_{s}"),
             (r"(?P<side>left|right)_ankle|(m_avg_|f_avg_)?(?P<side2>[LR])_Ankle", "foot_{s}")],
    "character_creator": [(r"CC_Base_(BoneRoot|Hip|Pelvis)", "hips"), (r"CC_Base_Waist", "belly"),
                          (r"CC_Base_Spine0[12]", "chest"), (r"CC_Base_Neck\w*", "neck"),
                          (r"CC_Base_Head", "head"), (r"CC_Base_" + _R + r"_Clavicle", "chest"),
                          (r"CC_Base_" + _R + r"_Upperarm", "upper_arm_{s}"),
                          (r"CC_Base_" + _R + r"_Forearm", "forearm_{s}"), (r"CC_Base_" + _R + r"_Hand", "hand_{s}"),
                          (r"CC_Base_" + _R + r"_Thigh", "thigh_{s}"), (r"CC_Base_" + _R + r"_Calf", "shin_{s}"),
                          (r"CC_Base_" + _R + r"_Foot", "foot_{s}")],
    "anny": [(r"root", "hips"), (r"pelvis\.(?P<side>[LR])", "hips"), (r"spine05", "hips"),
             (r"spine04", "belly"), (r"spine02", "chest"), (r"clavicle\.(?P<side>[LR])", "chest"),
             (r"neck01", "neck"), (r"head", "head"), (r"upperarm01\.(?P<side>[LR])", "upper_arm_{s}"),
             (r"lowerarm01\.(?P<side>[LR])", "forearm_{s}"), (r"wrist\.(?P<side>[LR])", "hand_{s}"),
             (r"upperleg01\.(?P<side>[LR])", "thigh_{s}"), (r"lowerleg01\.(?P<side>[LR])", "shin_{s}"),
             (r"foot\.(?P<side>[LR])", "foot_{s}")],
}
_COMPILED = {scheme: [(re.compile(p), part) for p, part in rules] for scheme, rules in SCHEMES.items()}


def bare_name(joint: str) -> str:
    """A joint's name less any namespace or path exporters put before it (``mixamorig:``, ``Armature|``)."""
    return re.split(r"[:|]", joint)[-1]


def scheme_part(scheme: str, joint: str) -> str | None:
    """The part ``scheme`` gives the joint named ``joint``, or None where it names no segment there."""
    name = bare_name(joint)
    for pattern, part in _COMPILED[scheme]:
        m = pattern.fullmatch(name)
        if m:
            side = next((v for k, v in m.groupdict().items() if k.startswith("side") and v), "")
            return part.format(s=side[0].lower()) if "{s}" in part else part
    return None


def scheme_joint_parts(scheme: str, joint_names: list[str]) -> dict[str, str]:
    """{joint: part} of the joints ``scheme`` names."""
    found = {j: scheme_part(scheme, j) for j in joint_names}
    return {j: p for j, p in found.items() if p is not None}


def recognised_joint_parts(joint_names: list[str]) -> tuple[str, dict[str, str]] | None:
    """(scheme, {joint: part}) of the scheme that names the most of ``joint_names`` among those that name the
    hips, both thighs and both upper arms; None when none does."""
    best = None
    for scheme in SCHEMES:
        mapped = scheme_joint_parts(scheme, joint_names)
        if set(ESSENTIAL) <= set(mapped.values()) and (best is None or len(mapped) > len(best[1])):
            best = (scheme, mapped)
    return best
