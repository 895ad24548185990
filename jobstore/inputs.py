"""A job's inputs as the solver sees them: stored uploads or a bundled example, its options (and the
iteration cap they set), and the start of a re-solve (from_job: the earlier job's result).

The API calls these before queueing (so a bad upload, or a contact group the pose does not have, is refused
with the solver's own reason: the API itself runs no geometry) and the worker calls them again to run the job;
every InputError they raise names a form field (``source_pose``, ``segmentation``,
``example``, ``options.max_iterations``) as its ``source``.
"""
import json
import re
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from solver.io.cases import load_case
from solver.errors import InputError, field_error
from solver.io.frames import FrameSequence
from solver.io.inputs import FILE_FIELDS, InputFile, example_inputs, input_kind, read_inputs  # noqa: F401 (FILE_FIELDS, input_kind: the API's too)
from solver.io.meshes import mesh_bytes, read_mesh, read_trimesh
from solver.limits import DEFAULT_LIMITS, InputLimits, loads_json
from solver.options import TransferOptions, preset_options
from solver.io.sequences import load_sequence_case
from solver.io.transfer_inputs import TransferInputs
from solver.solve.transfer import list_contact_groups

from jobstore.records import JobRecord

_EXAMPLE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
# a from_job job's copy of the earlier job's result, in its inputs/: the vertices it starts from
START_FILE = "start.ply"
# a bundled case's naive transfer (the source pose's per-part motion applied to the target, tools/make_examples.py),
# which a viewer can lay over the result
NAIVE_FIELD = "target_pose_naive"
# a job whose target has a mesh of its own keeps its result on the source's template too: what a re-solve
# starts from (its result.* are on the target's mesh)
TEMPLATE_RESULT = "template_result.ply"
# where each kind of bundled example lives under examples_dir, and the file that makes a folder one
EXAMPLE_KINDS = {"pose": ("", "case.npz"), "sequence": ("sequences", "sequence.npz")}


def find_example(examples_dir: Path, name: str) -> tuple[str, Path]:
    """(kind, folder) of the bundled example ``name``: a case ``examples/<name>/`` (kind ``pose``) or a pose
    sequence ``examples/sequences/<name>/`` (kind ``sequence``; a case of the same name wins), or
    InputError('example') if there is none."""
    if _EXAMPLE_NAME.match(name) and not name.startswith("."):
        for kind, (sub, marker) in EXAMPLE_KINDS.items():
            folder = Path(examples_dir) / sub / name
            if (folder / marker).exists():
                return kind, folder
    raise InputError("example", f"no bundled example named '{name}' (GET /v1/examples lists the cases, "
                                f"GET /v1/examples?kind=sequence the sequences)")


def example_dir(examples_dir: Path, name: str) -> Path:
    """Folder of the bundled example ``name`` (a case or a sequence), or InputError('example') if there is none."""
    return find_example(examples_dir, name)[1]


def example_info(examples_dir: Path, name: str) -> dict:
    """The case.json of an example ({} if it has none)."""
    path = example_dir(examples_dir, name) / "case.json"
    return json.loads(path.read_text()) if path.exists() else {}


def resolve_options(options_json: str | None, defaults: dict | None = None) -> TransferOptions:
    """Solver options from the form's JSON text; ``defaults`` (an example's up/ground) apply unless given."""
    values = {}
    if options_json:
        values = loads_json(options_json, "options")  # no NaN/Infinity, no nesting past the parser
        if not isinstance(values, dict):
            raise InputError("options", "must be a JSON object of solver options")
    values = {**(defaults or {}), **values}
    preset = values.pop("preset", "default")
    try:
        return preset_options(preset, **values)
    except ValidationError as exc:
        raise field_error(exc, "options") from None
    except (ValueError, TypeError) as exc:
        raise InputError("options.preset", str(exc)) from None


def example_defaults(examples_dir: Path, name: str) -> dict:
    """Options an example case fixes unless the request overrides them (up axis, ground)."""
    info = example_info(examples_dir, name)
    return {k: info[k] for k in ("up", "ground") if info.get(k) is not None}


def rerun_defaults(earlier: dict, options_json: str | None) -> dict:
    """The options a from_job submission's ``options`` (JSON text) apply over: the earlier job's (a full
    TransferOptions dump), or only its up axis and ground when the new options name a preset (the earlier
    values would otherwise override every value of that preset)."""
    try:
        values = loads_json(options_json, "options") if options_json else {}
    except InputError:
        values = {}  # resolve_options reports it
    if isinstance(values, dict) and "preset" in values:
        return {k: earlier[k] for k in ("up", "ground") if k in earlier}
    return earlier


def iteration_cap(record: JobRecord) -> int | None:
    """The iteration cap the solver runs the job under: options.restart_max_iterations for a re-solve from an
    earlier job's result (solver.solve.transfer caps a warm start so), options.max_iterations otherwise."""
    return record.options.get("restart_max_iterations" if record.from_job else "max_iterations")


def load_job_start(folder: Path, record: JobRecord, limits: InputLimits = DEFAULT_LIMITS) -> np.ndarray | None:
    """(n, 3) vertices, input units, that the job stored in ``folder`` starts from: the earlier job's result for
    a from_job job (inputs/START_FILE), None for a cold start."""
    if record.from_job is None:
        return None
    return read_mesh(folder / "inputs" / START_FILE, limits=limits)[0]


def job_files(folder: Path, record: JobRecord) -> dict[str, InputFile]:
    """The uploaded files of the job stored in ``folder`` (its inputs/), each named in errors by its form field.
    Their bytes, never their paths: an uploaded OBJ's material library is not looked for beside it."""
    return {field: InputFile((folder / "inputs" / name).read_bytes(), name, field)
            for field, name in record.files.items()}


def load_job_inputs(folder: Path, record: JobRecord, examples_dir: Path, limits: InputLimits = DEFAULT_LIMITS,
                    fps: float | None = None) -> tuple[TransferInputs, FrameSequence | None]:
    """(inputs, frames) of the job stored in ``folder``, read and validated (solver.io.inputs.read_inputs: frames
    None for a one-pose job), or of its bundled example; ``limits``: the deployment's (Settings.input_limits),
    checked before each file is decoded. ``fps``: the rate a source_animated file is sampled at (default: the
    record's sequence options' fps, else its keyframes); its sequence options' mesh and animation choose what of
    it is read. A target of another topology has target_rest None and its own mesh in ``target``: fit it with
    solver.registration.target.fit_target, or read a sequence job's stored fit (jobstore.sequences.stored_fit)."""
    if record.example is not None:
        return example_inputs(example_dir(examples_dir, record.example))
    chosen = (record.sequence or {}).get("options") or {}
    return read_inputs(job_files(folder, record), limits, fps if fps is not None else chosen.get("fps"),
                       chosen.get("mesh"), chosen.get("animation"))


def listed_contact_groups(folder: Path, record: JobRecord, examples_dir: Path, options: TransferOptions,
                          limits: InputLimits = DEFAULT_LIMITS) -> list[dict]:
    """The contact groups of the stored one-pose job's source pose (solver.solve.transfer.list_contact_groups,
    each with its vertex_ids) under ``options``: what the API answers before the result has its own."""
    inputs, _ = load_job_inputs(folder, record, examples_dir, limits)
    return list_contact_groups(inputs, options, vertex_ids=True)


def input_mesh_glb(folder: Path, record: JobRecord, examples_dir: Path, field: str,
                   limits: InputLimits = DEFAULT_LIMITS) -> bytes:
    """Input mesh ``field`` (source_rest, source_pose, target_rest, or NAIVE_FIELD of a bundled case) of a stored
    job, encoded as GLB for viewers (an uploaded target_rest with its UVs, material and texture)."""
    if record.example is not None:
        V, F = _example_mesh(examples_dir, record, field)
    else:
        name = record.files.get(field)
        animated = record.files.get("source_animated")
        if name is None and field == "source_rest" and animated is not None:  # a skinned source: its bind pose
            from solver.io.skinning import read_skinned
            chosen = ((record.sequence or {}).get("options") or {}).get("mesh")  # the character the job reads
            skinned = read_skinned((folder / "inputs" / animated).read_bytes(), animated, limits, chosen)
            return mesh_bytes(skinned.rest, skinned.faces, "glb")
        if name is None:  # e.g. a sequence job has source_frames instead of source_pose; only a case has a naive
            raise InputError(field, f"this job has no {field} input")
        if field == "target_rest":  # as the job read it, with its visual: the page draws a textured target's texture
            target = read_trimesh((folder / "inputs" / name).read_bytes(), name, limits)
            return mesh_bytes(target.vertices, target.faces, "glb", target.visual)
        V, F = read_mesh((folder / "inputs" / name).read_bytes(), name, limits)
    return mesh_bytes(V, F, "glb")


def _example_mesh(examples_dir: Path, record: JobRecord, field: str):
    """(vertices, faces) of input ``field`` of the job's bundled example (a case or a sequence)."""
    path = example_dir(examples_dir, record.example)
    if record.kind == "sequence":
        case = load_sequence_case(path)
        meshes = {"source_rest": case.source_rest, "target_rest": case.target_rest}
    else:
        case = load_case(path)
        meshes = case.meshes
    if field not in meshes:
        raise InputError(field, f"this job has no {field} input")
    return meshes[field], case.faces
