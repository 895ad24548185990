"""``contacts``: list the source pose's contact groups before any solve, to choose which to drop or keep.

Each group is one line: id, kind (pose, morphology, ground), whether the solve
would hold it with the given options, its vertex count and its centroid on
source_pose (input units). A girth contact (a morphology kind) needs the
target: the case's, or --target-rest. An id, or a part pair ``partA~partB``, is what the
options' ``contacts.drop`` and ``contacts.keep`` lists name (``run --options``,
``submit --options``); an unknown one exits 2 here as it would there.
"""
import json
from pathlib import Path

from cli.local import inputs_from_args, is_sequence_case, options_from_args
from solver.errors import InputError
from solver.io.meshes import write_bytes_atomic
from solver.options import PRESETS
from solver.solve.transfer import list_contact_groups


def register(sub) -> None:
    contacts = sub.add_parser("contacts", help="list the source pose's contact groups (before any solve)")
    contacts.add_argument("--case", type=Path, help="a bundled example folder instead of the input files")
    contacts.add_argument("--source-rest", type=Path)
    contacts.add_argument("--source-pose", type=Path)
    contacts.add_argument("--segmentation", type=Path)
    contacts.add_argument("--target-rest", type=Path, help="the target, to tell the girth contacts (a heavy "
                                                           "source's standing thighs onto a thin target); "
                                                           "without it (and --case) none is told")
    contacts.add_argument("--preset", choices=sorted(PRESETS), default="default")
    contacts.add_argument("--up", choices=["x", "y", "z", "-x", "-y", "-z"])
    contacts.add_argument("--ground", help="auto, none or a height in the meshes' units")
    contacts.add_argument("--options", type=Path, help="JSON file of solver options (morphology_contacts, "
                                                       "contacts.drop/keep, contact_threshold_ratio, ...)")
    contacts.add_argument("--json", type=Path, help="also write the groups here as a JSON list")
    contacts.set_defaults(func=cmd_contacts)


def group_line(group: dict) -> str:
    """One group as a line: id, kind, held, vertex count, centroid (input units)."""
    x, y, z = group["centroid"]
    held = "held" if group["held"] else "not held"
    return f"{group['id']:<24} {group['kind']:<10} {held:<8} {group['vertices']:>6} vertices  at ({x:.4f}, " \
           f"{y:.4f}, {z:.4f})"


def cmd_contacts(args) -> int:
    if is_sequence_case(args.case):
        raise InputError("--case", "a sequence folder: contact groups are listed for one pose (give a case folder "
                                   "or --source-pose)")
    options = options_from_args(args)
    groups = list_contact_groups(inputs_from_args(args, target=args.target_rest is not None), options)
    if args.json is not None:
        write_bytes_atomic(args.json, json.dumps(groups, indent=1).encode())
    for group in groups:
        print(group_line(group))
    if not groups:
        print("no contacts in this pose")
    return 0
