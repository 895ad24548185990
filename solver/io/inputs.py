"""A transfer's inputs: the source's rest and pose on one template (or its frames), the target, and the part
segmentation, read from the files that give them and checked. The one way in for the command line, the API and
the worker.

- ``INPUT_KINDS``: which files go together (one pose, a sequence of mesh frames, a skinned animated glTF).
- ``input_kind(files, ...)``: the kind the fields given make, or InputError naming the field that does not fit.
- ``read_inputs(files, limits, ...)``: (TransferInputs, FrameSequence or None) from those files.
- ``example_inputs(folder, target)``: the same of a bundled example (a case or a sequence).
- ``file_at(path)``: a file given by path (an .fbx converted to GLB on the way in); ``read_file``: a reader of one,
  its errors named by the file's label.
"""
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

import trimesh

from solver.errors import InputError
from solver.io.cases import case_inputs, load_case
from solver.io.fbx import fbx_to_glb
from solver.io.frames import FrameSequence
from solver.io.meshes import mesh_arrays, read_mesh, read_trimesh
from solver.io.sequences import check_sequence_template, load_sequence_case, read_sequence
from solver.io.skinning import animated_source
from solver.io.transfer_inputs import TransferInputs, validate_inputs
from solver.io.validate import check_mesh
from solver.limits import DEFAULT_LIMITS, InputLimits, renamed

@dataclass(frozen=True)
class InputKind:
    """One way of giving a transfer's inputs: the files it needs and those it may also take."""
    name: str
    required: tuple[str, ...]
    optional: tuple[str, ...] = ()


# what each kind is told apart by is its source file (source_animated, source_frames, else one source_pose)
INPUT_KINDS = {kind.name: kind for kind in (
    InputKind("pose", ("source_rest", "source_pose", "target_rest", "segmentation")),
    InputKind("frames", ("source_rest", "source_frames", "target_rest", "segmentation")),
    InputKind("animated", ("source_animated", "target_rest"), ("segmentation", "joint_parts")),
)}
FILE_FIELDS = ("source_rest", "source_pose", "source_frames", "source_animated", "target_rest", "segmentation",
               "joint_parts")


def input_kind(files: Collection[str], example: str | None = None, options: Collection[str] = (),
               from_job: bool = False, spell: Callable[[str], str] = str, where: str | None = None,
               alternative: str = "") -> str:
    """The kind of inputs the file fields ``files`` make: 'pose', 'frames' or 'animated'; with ``example`` (the
    kind of the bundled example given instead of files: 'pose', 'sequence', or 'any' where the caller cannot
    tell) that kind; with ``from_job`` (a re-solve of an earlier job's inputs) 'from_job'. ``options``: the
    sequence options given (as the caller spells them), which a one-pose transfer refuses.

    InputError otherwise, naming the field as ``spell`` writes it (a form field, a command-line flag); ``where``
    (e.g. 'command line') instead of the first missing field; ``alternative`` ends the missing message (e.g.
    ' (or give --case)')."""
    given = [f for f in FILE_FIELDS if f in files]
    if from_job:
        others = [*map(spell, given), *options, *([spell("example")] if example else [])]
        if others:
            raise InputError(spell("from_job"), f"reuses that job's inputs: give no {', '.join(others)} with it")
        return "from_job"
    if example is not None and given:
        raise InputError(where or spell("example"), f"give {spell('example')} or the files "
                                                    f"({', '.join(map(spell, given))}), not both")
    kind = example or ("animated" if "source_animated" in given else "frames" if "source_frames" in given
                       else "pose")
    if options and kind == "pose":
        raise InputError(next(iter(options)), f"only with {spell('source_frames')}, {spell('source_animated')} "
                                              f"(or a sequence {spell('example')})")
    if example is None:
        _check_fields(INPUT_KINDS[kind], given, spell, where, alternative)
    return kind


def _check_fields(kind: InputKind, given: list[str], spell: Callable[[str], str], where: str | None,
                  alternative: str) -> None:
    """InputError for a file ``kind`` does not take (the first clash) or the files it needs and were not given."""
    if "source_frames" in given and "source_pose" in given:
        raise InputError(where or spell("source_pose"), f"give {spell('source_frames')} (a sequence) or "
                                                         f"{spell('source_pose')} (one pose), not both")
    if kind.name == "animated":
        clash = [f for f in ("source_rest", "source_pose", "source_frames") if f in given]
        if clash:
            raise InputError(where or spell(clash[0]), f"give {spell('source_animated')} or {spell(clash[0])}, not "
                                                        "both: its bind pose is the source's rest and its animation "
                                                        "the frames")
    if "joint_parts" in given and kind.name != "animated":
        raise InputError(spell("joint_parts"), f"only with {spell('source_animated')} (it groups a skin's joints "
                                               "into parts)")
    missing = [f for f in kind.required if f not in given]
    if missing:
        raise InputError(where or spell(missing[0]), f"missing {', '.join(map(spell, missing))}{alternative}")


@dataclass(frozen=True)
class InputFile:
    """One input file: ``data``, its bytes or a path (an OBJ's material and texture are found next to a path);
    ``name``, the file's name (its extension is its format); ``label``, what an error about it names (the file's
    name on the command line, the form field in the API)."""
    data: bytes | Path
    name: str
    label: str

    def read_bytes(self) -> bytes:
        return self.data if isinstance(self.data, bytes) else Path(self.data).read_bytes()


def file_at(path: Path, label: str | None = None) -> InputFile:
    """The InputFile of ``path`` (labelled by its name), or InputError naming it if there is none. An .fbx is
    the GLB Blender makes of it (solver.io.fbx), named ``NAME.fbx.glb`` and labelled as the .fbx, so that the
    glTF readers read it and their errors name the file given."""
    path = Path(path)
    if not path.is_file():
        raise InputError(str(path), "no such file")
    label = label or path.name
    if path.suffix.lower() == ".fbx":
        return InputFile(fbx_to_glb(path, label), f"{path.name}.glb", label)
    return InputFile(path, path.name, label)


def read_file(file: InputFile, reader, *args, as_bytes: bool = False):
    """``reader(file.data, file.name, *args)`` (the file's bytes ``as_bytes``, for a reader that takes no path), its
    errors about the file (or a member of it: a zip's frame) named by the file's label."""
    try:
        return reader(file.read_bytes() if as_bytes else file.data, file.name, *args)
    except InputError as exc:
        ours = exc.source.startswith(file.name) and file.label != file.name
        raise (renamed(exc, file.label) if ours else exc) from None


def _labels(files: dict[str, InputFile], fields: tuple[str, ...]) -> list[str]:
    """The labels of ``fields``' files, a label already taken by an earlier one replaced by its field."""
    labels = []
    for field in fields:
        label = files[field].label
        labels.append(field if label in labels else label)
    return labels


def read_inputs(files: dict[str, InputFile], limits: InputLimits = DEFAULT_LIMITS, fps: float | None = None,
                mesh: str | None = None, animation: str | None = None
                ) -> tuple[TransferInputs, FrameSequence | None]:
    """(inputs, frames) of the files ``{field: InputFile}`` of one INPUT_KINDS kind: a one-pose transfer's (frames
    None), or a sequence's (the inputs with frame 0 as source_pose; a skinned source_animated file's bind pose and
    animation at ``fps`` or its keyframes, its character ``mesh`` and its ``animation``: solver.io.skinning). The
    target is read with its visual, of any topology; ``limits`` are checked before each file is decoded."""
    kind = input_kind(files)
    target = read_file(files["target_rest"], read_trimesh, limits)
    if kind == "animated":
        name = files["source_animated"].label
        seg, parts = files.get("segmentation"), files.get("joint_parts")
        source = read_file(files["source_animated"], animated_source, fps, seg and seg.read_bytes(),
                           parts and parts.read_bytes(), limits, seg.label if seg else "segmentation",
                           parts.label if parts else "joint_parts", mesh, animation, as_bytes=True)
        V_sr, F, frames = source.rest, source.faces, source.frames
        pose = (frames.frames[0], F)
        segmentation, seg_label = source.segmentation.to_json(), "segmentation"
        labels = [name, f"{name} frame 0", files["target_rest"].label if files["target_rest"].label != name
                  else "target_rest"]
    else:
        V_sr, F = read_file(files["source_rest"], read_mesh, limits)
        check_mesh(files["source_rest"].label, V_sr, F)
        if kind == "frames":
            frames = read_file(files["source_frames"], read_sequence, limits)
            check_sequence_template(frames, len(V_sr), F, files["source_frames"].label)
            pose = (frames.frames[0], F)
        else:
            frames, pose = None, read_file(files["source_pose"], read_mesh, limits)
        segmentation, seg_label = files["segmentation"].read_bytes(), files["segmentation"].label
        labels = _labels(files, ("source_rest", "source_frames" if frames is not None else "source_pose",
                                 "target_rest"))
        if frames is not None:
            labels[1] = f"{labels[1]} frame 0"
    meshes = dict(zip(labels, ((V_sr, F), pose, mesh_arrays(target))))
    return validate_inputs(meshes, segmentation, seg_label, target), frames


def example_inputs(folder: Path, target: trimesh.Trimesh | None = None
                   ) -> tuple[TransferInputs, FrameSequence | None]:
    """(inputs, frames) of the bundled example ``folder``: a case (case.npz: frames None) or a pose sequence
    (sequence.npz, made consistent by tools/make_sequences.py: frame 0 as source_pose); ``target``: a target mesh
    of one's own (read_trimesh) instead of the example's."""
    folder = Path(folder)
    if not (folder / "sequence.npz").exists():
        return case_inputs(load_case(folder), target), None
    case = load_sequence_case(folder)
    meshes = {"source_rest": (case.source_rest, case.faces), "source_frames": (case.frames[0], case.faces),
              "target_rest": (case.target_rest, case.faces) if target is None else mesh_arrays(target)}
    return (validate_inputs(meshes, case.segmentation, f"{case.path}/segmentation.json", target),
            FrameSequence(case.frames, case.fps, case.faces))
