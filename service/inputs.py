"""A job's inputs as the solver sees them: stored uploads or a bundled example, and its options.

The API calls these before queueing (so a bad upload is refused with the
solver's own reason) and the worker calls them again to run the job; every
InputError they raise names a form field (``source_pose``, ``segmentation``,
``example``, ``options.max_iterations``) as its ``source``.
"""
import json
import re
from pathlib import Path

from pydantic import ValidationError

from solver.cases import case_inputs, list_cases, load_case
from solver.errors import InputError
from solver.mesh_io import mesh_bytes, read_mesh
from solver.options import TransferOptions, preset_options
from solver.transfer import TransferInputs, validate_inputs

from service.schemas import MESH_FIELDS, ExampleCase, JobRecord

_EXAMPLE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def example_dir(examples_dir: Path, name: str) -> Path:
    """Folder of the bundled example ``name``, or InputError('example') if there is none."""
    if not _EXAMPLE_NAME.match(name) or name.startswith(".") or not (Path(examples_dir) / name / "case.npz").exists():
        raise InputError("example", f"no bundled example named '{name}' (GET /v1/examples lists them)")
    return Path(examples_dir) / name


def example_info(examples_dir: Path, name: str) -> dict:
    """The case.json of an example ({} if it has none)."""
    path = example_dir(examples_dir, name) / "case.json"
    return json.loads(path.read_text()) if path.exists() else {}


def list_examples(examples_dir: Path) -> list[ExampleCase]:
    """Every bundled example with its description, sorted by name."""
    cases = []
    for folder in list_cases(examples_dir):
        info = example_info(examples_dir, folder.name)
        cases.append(ExampleCase(name=folder.name, description=info.get("description", ""),
                                 up=info.get("up"), ground=info.get("ground")))
    return cases


def resolve_options(options_json: str | None, defaults: dict | None = None) -> TransferOptions:
    """Solver options from the form's JSON text; ``defaults`` (an example's up/ground) apply unless given."""
    values = {}
    if options_json:
        try:
            values = json.loads(options_json)
        except json.JSONDecodeError as exc:
            raise InputError("options", f"not valid JSON ({exc})") from None
        if not isinstance(values, dict):
            raise InputError("options", "must be a JSON object of solver options")
    values = {**(defaults or {}), **values}
    preset = values.pop("preset", "default")
    try:
        return preset_options(preset, **values)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise InputError(f"options.{where}" if where else "options", err["msg"]) from None
    except (ValueError, TypeError) as exc:
        raise InputError("options.preset", str(exc)) from None


def example_defaults(examples_dir: Path, name: str) -> dict:
    """Options an example case fixes unless the request overrides them (up axis, ground)."""
    info = example_info(examples_dir, name)
    return {k: info[k] for k in ("up", "ground") if info.get(k) is not None}


def load_job_inputs(folder: Path, record: JobRecord, examples_dir: Path) -> TransferInputs:
    """Read and validate the inputs of the job stored in ``folder`` (its inputs/ or its example)."""
    if record.example is not None:
        return case_inputs(load_case(example_dir(examples_dir, record.example)))
    meshes = {}
    for field in MESH_FIELDS:
        name = record.files[field]
        try:
            meshes[field] = read_mesh((folder / "inputs" / name).read_bytes(), name)
        except InputError as exc:
            raise InputError(field, exc.reason) from None
    segmentation = (folder / "inputs" / record.files["segmentation"]).read_bytes()
    return validate_inputs(meshes, segmentation, "segmentation")


def input_mesh_glb(folder: Path, record: JobRecord, examples_dir: Path, field: str) -> bytes:
    """Input mesh ``field`` (source_rest, source_pose, target_rest) of a stored job, encoded as GLB for viewers."""
    if record.example is not None:
        case = load_case(example_dir(examples_dir, record.example))
        V, F = case.meshes[field], case.faces
    else:
        name = record.files.get(field)
        if name is None:  # e.g. a sequence job has source_frames instead of source_pose
            raise InputError(field, f"this job has no {field} input")
        V, F = read_mesh((folder / "inputs" / name).read_bytes(), name)
    return mesh_bytes(V, F, "glb")
