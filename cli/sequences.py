"""The sequence flags ``run --source-frames`` (cli.local) and ``submit --source-frames`` (cli.remote) share.

Both commands register them with ``add_sequence_arguments`` and turn them into
SequenceOptions with ``sequence_options``: the --sequence-options JSON file
first, then the flags over it. An invalid value is an InputError naming the
flag (``--cutoff: Input should be greater than 0``) or, for a value from the
file, the file and the option.
"""
from pathlib import Path

from pydantic import ValidationError

from solver.errors import InputError, field_error
from solver.limits import loads_json
from solver.sequence.solve import SequenceOptions

# flag (its argparse dest) -> the SequenceOptions field it sets
FLAG_FIELDS = {"fps": "fps", "cutoff": "cutoff_hz", "chunk_frames": "chunk_frames",
               "warm_iters": "warm_max_iterations", "mesh": "mesh", "animation": "animation", "rig_out": "rig_out",
               "corrective_tolerance": "corrective_tolerance"}


def _default(field: str):
    return SequenceOptions.model_fields[field].default


def add_sequence_arguments(parser) -> None:
    """--source-frames and the sequence flags, as one argument group of ``parser``."""
    seq = parser.add_argument_group("sequences (--source-frames or --source-animated instead of --source-pose)")
    seq.add_argument("--source-frames", type=Path,
                     help="a pose sequence instead of --source-pose: .zip of per-frame meshes, .npz (frames), "
                          ".glb/.gltf with morph targets; the result is .glb (animated), .npz, .zip or .usdc")
    seq.add_argument("--source-animated", type=Path,
                     help="a skinned, animated .glb/.gltf instead of --source-rest and --source-pose: every mesh "
                          "bound to its skin, seams welded, node scale applied; its bind pose is the source's rest, "
                          "its animation (linear blend skinning) the frames, its skin weights grouped by the joint "
                          "names (Mixamo, Unreal, Rigify, SMPL, Character Creator, anny) the segmentation unless "
                          "--segmentation or --joint-parts is given")
    seq.add_argument("--joint-parts", type=Path,
                     help="with --source-animated: JSON {joint name: part name} grouping the skin's joints into "
                          "parts (unnamed joints take their nearest named ancestor's part)")
    seq.add_argument("--mesh", help="with --source-animated: the character to read where the file holds several "
                                    "(a skin's, mesh's or node's name; the error lists them)")
    seq.add_argument("--animation", help="with --source-animated: the animation to retarget, by name or index "
                                         "(default: the first; the report names it)")
    seq.add_argument("--fps", type=float, help="frame rate (default: the file's, else 30); with --source-animated "
                                               "the animation is sampled at this rate (default: at its keyframes)")
    seq.add_argument("--cutoff", type=float, help=f"low-pass cut-off, Hz (default {_default('cutoff_hz'):g})")
    seq.add_argument("--no-filter", action="store_true", help="no temporal filter")
    seq.add_argument("--chunk-frames", type=int, help=f"frames per chunk, each started cold "
                                                      f"(default {_default('chunk_frames')}; 0: one chain)")
    seq.add_argument("--warm-iters", type=int, help=f"iteration cap of a warm-started frame "
                                                    f"(default {_default('warm_max_iterations')})")
    seq.add_argument("--rig-out", choices=("auto", "skeletal", "vertex"),
                     help="the result on the target's own skeleton (skeletal: its joints animated, corrective "
                          "morph targets where skinning misses the solved surface; a target with no skin gets the "
                          "--source-animated skeleton, carried onto its mesh) or as one morph target a frame "
                          "(vertex); auto (default): skeletal for a skinned glTF/GLB target")
    seq.add_argument("--corrective-tolerance", type=float,
                     help=f"skeletal: 99 %% of the delivered vertices within this many metres of the solved frames "
                          f"(default {_default('corrective_tolerance'):g})")
    seq.add_argument("--sequence-options", type=Path,
                     help="JSON file of further sequence options (solver/sequence/solve.py SequenceOptions)")


def json_file(path: Path | None) -> dict:
    """The JSON object in ``path`` ({} for None); InputError naming the file otherwise."""
    if path is None:
        return {}
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), f"not a JSON object of options ({exc})") from None
    values = loads_json(text, str(path), "JSON object of options")
    if not isinstance(values, dict):
        raise InputError(str(path), "must be a JSON object of options")
    return values


def sequence_flags_given(args) -> list[str]:
    """The sequence flags (not --source-frames / --source-animated) given on the command line."""
    given = [f"--{dest.replace('_', '-')}" for dest in FLAG_FIELDS if getattr(args, dest) is not None]
    if args.no_filter:
        given.append("--no-filter")
    if args.sequence_options is not None:
        given.append("--sequence-options")
    return given


def sequence_options(args) -> SequenceOptions:
    """Validated SequenceOptions from --sequence-options and the flags over it; only what they set is set
    (``model_dump(exclude_unset=True)`` is what the user asked for)."""
    values = json_file(args.sequence_options)
    flags = {}
    for dest, field in FLAG_FIELDS.items():
        if getattr(args, dest) is not None:
            values[field] = getattr(args, dest)
            flags[field] = f"--{dest.replace('_', '-')}"
    if args.no_filter:
        values["filter"] = False
        flags["filter"] = "--no-filter"
    try:
        return SequenceOptions(**values)
    except ValidationError as exc:
        raise field_error(exc, str(args.sequence_options), flags, sep=": ") from None
