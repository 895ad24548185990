"""``segment`` and ``export-frame``: what the project reads of a skinned character, written out to look at or to
edit: the segmentation it derives from the skin weights, and one frame of an animation as a mesh.

Both read the file as ``run --source-animated`` does (solver.io.skinning: every mesh of its skin, seams welded,
node scale applied) and write on the file's own vertices, in its order, so that the segmentation can go back in
as ``--segmentation`` and the frame lines up with the file in any viewer.
"""
import json
from pathlib import Path

import numpy as np

from solver.errors import InputError
from solver.io.meshes import WRITE_FORMATS, write_bytes_atomic, write_mesh
from solver.io.skinning import animated_source


def register(sub) -> None:
    seg = sub.add_parser("segment", help="write the segmentation derived from a skinned character's weights")
    _character_arguments(seg)
    seg.add_argument("--joint-parts", type=Path, help="JSON {joint name: part name} (default: the joint names' "
                                                      "scheme, else the hierarchy)")
    seg.add_argument("--out", type=Path, required=True, help="the segmentation JSON (labels for the file's vertices)")
    seg.set_defaults(func=cmd_segment)
    frame = sub.add_parser("export-frame", help="write one frame of a skinned character's animation as a mesh")
    _character_arguments(frame)
    frame.add_argument("--frame", type=int, default=0, help="the frame (at the keyframes, or at --fps; default 0)")
    frame.add_argument("--fps", type=float, help="sample the animation at this rate (default: at its keyframes)")
    frame.add_argument("--out", type=Path, required=True,
                       help=f"the mesh ({', '.join('.' + f for f in WRITE_FORMATS)})")
    frame.set_defaults(func=cmd_export_frame)


def _character_arguments(parser) -> None:
    parser.add_argument("--source-animated", type=Path, required=True, help="a skinned .glb/.gltf")
    parser.add_argument("--mesh", help="the character to read where the file holds several")
    parser.add_argument("--animation", help="the animation, by name or index (default: the first)")


def _read(args, fps: float | None = None, joint_parts: Path | None = None):
    path = args.source_animated
    if not path.exists():
        raise InputError(str(path), "no such file")
    if joint_parts is not None and not joint_parts.exists():
        raise InputError(str(joint_parts), "no such file")
    return animated_source(path.read_bytes(), path.name, fps,
                           joint_parts=None if joint_parts is None else joint_parts.read_bytes(),
                           joint_parts_source=joint_parts.name if joint_parts else "joint_parts",
                           mesh=args.mesh, animation=args.animation)


def cmd_segment(args) -> int:
    source = _read(args, joint_parts=args.joint_parts)
    seg = source.segmentation.to_json()
    labels = np.asarray(seg["labels"])[source.skinned.weld.of]  # the file's vertices, seam copies alike
    seg = {**seg, "labels": labels.tolist()}
    write_bytes_atomic(args.out, json.dumps(seg).encode())
    counts = np.bincount(labels, minlength=len(seg["parts"]))
    print(f"{args.out}: {len(seg['parts'])} parts from {source.read['parts_from']} on {len(labels)} vertices: "
          + ", ".join(f"{p} {c}" for p, c in zip(seg["parts"], counts)))
    return 0


def cmd_export_frame(args) -> int:
    source = _read(args, args.fps)
    frames = source.frames.frames
    if not 0 <= args.frame < len(frames):
        raise InputError("--frame", f"{args.frame} is not a frame of animation '{source.read['animation']}' "
                                    f"(0 to {len(frames) - 1})")
    weld = source.skinned.weld
    write_mesh(args.out, weld.unwelded(frames[args.frame]), weld.file_faces)
    print(f"{args.out}: frame {args.frame} of {len(frames)} of '{source.read['animation']}', "
          f"{len(weld.of)} vertices")
    return 0
