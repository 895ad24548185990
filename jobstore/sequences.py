"""Sequence jobs: a pose sequence split into chunks that run as RQ jobs in parallel, then one assembly job.

A submission with a ``source_frames`` file (instead of ``source_pose``), a
``source_animated`` file (a skinned, animated glTF instead of ``source_rest`` and
``source_pose``: solver.io.skinning; ``segmentation`` or a ``joint_parts`` JSON
optional), or ``example=<name>`` of a bundled sequence
(examples/sequences/<name>/), is a sequence job. It is validated whole before anything is queued (every frame's
vertex count, the template, the options), then

- the chunks of solver.sequence.solve.chunk_plan (a function of the frame count and
  the sequence options only, so the result never depends on how many workers
  happen to run) are enqueued as RQ jobs ``<id>_chunk<k>``
  (worker.sequence_jobs.run_chunk); any idle worker takes one;
- one job with the service's id (worker.sequence_jobs.assemble) depends on
  all of them (RQ ``depends_on``): it blends the chunks' overlaps, filters
  the trajectories, locks the pinned feet, measures every frame and writes
  result.glb (animated), result.npz, result.zip and result.usdc (time-sampled points).

Where a sequence job stands (its progress summed over the chunks) is
service.status.sequence_status.
"""
import json
from pathlib import Path

from pydantic import ValidationError
from rq import Callback, Retry
from rq.job import Dependency, Job
from rq.exceptions import NoSuchJobError

from solver.errors import InputError
from solver.io.meshes import read_mesh
from solver.segmentation import load_segmentation
from solver.sequence.solve import Chunk, SequenceOptions, chunk_plan, sequence_ground
from solver.io.sequences import (FrameSequence, animated_glb, check_sequence_template, load_sequence_case,
                                 read_sequence)
from solver.io.validate import check_mesh, check_same_template
from solver.io.limits import DEFAULT_LIMITS, InputLimits, loads_json, renamed

from jobstore.inputs import example_dir
from jobstore.records import JobRecord

FRAMES_FIELD = "source_frames"
ANIMATED_FIELD = "source_animated"
JOINT_PARTS_FIELD = "joint_parts"
SEQUENCE_TEXT = "sequence"
SEQUENCE_FILE_FIELDS = ("source_rest", "target_rest", "segmentation", FRAMES_FIELD)
ANIMATED_FILE_FIELDS = ("target_rest", ANIMATED_FIELD)  # segmentation, joint_parts optional
CHUNK_FUNCTION = "worker.sequence_jobs.run_chunk"
ASSEMBLE_FUNCTION = "worker.sequence_jobs.assemble"
CHUNK_FAILURE_CALLBACK = "worker.sequence_jobs.chunk_abandoned"
ASSEMBLE_FAILURE_CALLBACK = "worker.jobs.record_abandoned"
SEQUENCE_RESULT_FORMATS = ("glb", "npz", "zip", "usdc")


def chunk_job_id(job_id: str, index: int) -> str:
    return f"{job_id}_chunk{index}"


def resolve_sequence_options(text: str | None) -> SequenceOptions:
    """SequenceOptions from the form's ``sequence`` JSON text (errors name ``sequence.<option>``)."""
    values = {}
    if text:
        values = loads_json(text, SEQUENCE_TEXT)  # no NaN/Infinity, no nesting past the parser
        if not isinstance(values, dict):
            raise InputError(SEQUENCE_TEXT, "must be a JSON object of sequence options")
    try:
        return SequenceOptions(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise InputError(f"{SEQUENCE_TEXT}.{where}" if where else SEQUENCE_TEXT, err["msg"]) from None


def load_sequence_inputs(folder: Path, record: JobRecord, examples_dir: Path, limits: InputLimits = DEFAULT_LIMITS,
                         fps: float | None = None):
    """(source_rest, target_rest, faces, segmentation, FrameSequence) of a stored sequence job: its inputs/,
    validated, or its bundled sequence example (examples/sequences/<name>/, made consistent by
    tools/make_sequences.py). ``limits``: the deployment's (Settings.input_limits), checked before each file
    is decoded. ``fps``: the rate a source_animated file is sampled at (default: the record's sequence
    options' fps, else its keyframes)."""
    if record.example is not None:
        case = load_sequence_case(example_dir(examples_dir, record.example))
        seg = load_segmentation(case.segmentation, len(case.source_rest), case.faces, source="example")
        return case.source_rest, case.target_rest, case.faces, seg, FrameSequence(case.frames, case.fps, case.faces)
    if ANIMATED_FIELD in record.files:
        return _animated_inputs(folder, record, limits, fps if fps is not None else
                                ((record.sequence or {}).get("options") or {}).get("fps"))
    meshes = {}
    for field in ("source_rest", "target_rest"):
        name = record.files[field]
        try:
            meshes[field] = read_mesh((folder / "inputs" / name).read_bytes(), name, limits)
        except InputError as exc:
            raise renamed(exc, field) from None
    for field, (V, F) in meshes.items():
        check_mesh(field, V, F)
    check_same_template(meshes)
    (V_sr, F), (V_tr, _) = meshes.values()
    seg = load_segmentation((folder / "inputs" / record.files["segmentation"]).read_bytes(), len(V_sr), F,
                            source="segmentation")
    name = record.files[FRAMES_FIELD]
    try:
        frames = read_sequence((folder / "inputs" / name).read_bytes(), name, limits)
        check_sequence_template(frames, len(V_sr), F, name)
    except InputError as exc:
        raise renamed(exc, FRAMES_FIELD) from None
    return V_sr, V_tr, F, seg, frames


def _animated_inputs(folder: Path, record: JobRecord, limits: InputLimits, fps: float | None):
    """The inputs of a source_animated job: the skinned file's bind pose, frames and segmentation
    (solver.io.skinning.animated_source), the target checked against its template."""
    from solver.io.skinning import animated_source
    inputs = folder / "inputs"
    name = record.files[ANIMATED_FIELD]
    optional = {f: (inputs / record.files[f]).read_bytes() if f in record.files else None
                for f in ("segmentation", JOINT_PARTS_FIELD)}
    try:
        V_sr, F, seg, frames = animated_source((inputs / name).read_bytes(), name, fps, optional["segmentation"],
                                               optional[JOINT_PARTS_FIELD], limits)
    except InputError as exc:
        raise (renamed(exc, ANIMATED_FIELD) if exc.source == name else exc) from None
    target = record.files["target_rest"]
    try:
        V_tr, F_tr = read_mesh((inputs / target).read_bytes(), target, limits)
    except InputError as exc:
        raise renamed(exc, "target_rest") from None
    meshes = {ANIMATED_FIELD: (V_sr, F), "target_rest": (V_tr, F_tr)}
    for field, (V, faces) in meshes.items():
        check_mesh(field, V, faces)
    check_same_template(meshes)
    return V_sr, V_tr, F, seg, frames


def source_frames_glb(folder: Path, record: JobRecord, examples_dir: Path, limits: InputLimits = DEFAULT_LIMITS) -> bytes:
    """The source frames of a stored sequence job as an animated GLB (frame 0 the base, frame k morph target k-1,
    at the job's fps: what result.glb is for the result), for a viewer to play the two in step."""
    _, _, F, _, frames = load_sequence_inputs(folder, record, examples_dir, limits)
    return animated_glb(frames.frames, F, record.sequence["fps"])


def sequence_record(job_id: str, staging: Path, form, owner, options, created_at, examples_dir: Path,
                    example: str | None = None, limits: InputLimits = DEFAULT_LIMITS) -> JobRecord:
    """The validated JobRecord of a sequence submission, uploaded or ``example`` (a bundled sequence's name);
    InputError naming the field otherwise."""
    if "source_pose" in form.files:
        raise InputError("source_pose", "give source_frames (a sequence) or source_pose (one pose), not both")
    animated = ANIMATED_FIELD in form.files
    if animated:
        clash = [f for f in ("source_rest", FRAMES_FIELD) if f in form.files]
        if clash:
            raise InputError(clash[0], f"not with {ANIMATED_FIELD}: its bind pose is the source's rest and its "
                                       "animation the frames")
    elif JOINT_PARTS_FIELD in form.files:
        raise InputError(JOINT_PARTS_FIELD, f"only with {ANIMATED_FIELD} (it groups a skin's joints into parts)")
    fields = ANIMATED_FILE_FIELDS if animated else SEQUENCE_FILE_FIELDS
    missing = [f for f in fields if f not in form.files] if example is None else []
    if missing:
        raise InputError(missing[0], f"missing file field(s): {', '.join(missing)}")
    seq = resolve_sequence_options(form.text.get(SEQUENCE_TEXT))
    record = JobRecord(id=job_id, owner=owner, created_at=created_at, example=example, files=form.files,
                       uploaded_names=form.uploaded_names, options=options.model_dump(mode="json"),
                       kind="sequence")
    V_sr, V_tr, F, seg, frames = load_sequence_inputs(staging, record, examples_dir, limits, seq.fps)
    ground = sequence_ground(frames.frames, options)
    fps = float(seq.fps or frames.fps or 30.0)
    plan = chunk_plan(len(frames.frames), seq)
    record.sequence = {"frames": len(frames.frames), "fps": fps, "ground": ground,
                       "options": seq.model_dump(mode="json"),
                       "chunks": [{"index": c.index, "first": c.first, "start": c.start, "stop": c.stop,
                                   "rq_id": chunk_job_id(job_id, c.index)} for c in plan]}
    return record


def record_chunks(record: JobRecord) -> list[Chunk]:
    return [Chunk(c["index"], c["first"], c["start"], c["stop"]) for c in record.sequence["chunks"]]


def enqueue_sequence(queue, record: JobRecord) -> Job:
    """Enqueue every chunk job and the assembly job that depends on them all; returns the assembly job."""
    s, q = queue.settings, queue.queue
    common = dict(result_ttl=s.result_ttl_s, failure_ttl=s.failure_ttl_s,
                  retry=Retry(max=s.retries) if s.retries else None)
    chunks = []
    for c in record.sequence["chunks"]:
        chunks.append(q.enqueue(CHUNK_FUNCTION, record.id, c["index"], job_id=c["rq_id"],
                                description=f"shape transfer {record.id} chunk {c['index']}",
                                job_timeout=s.job_timeout_s, on_failure=Callback(CHUNK_FAILURE_CALLBACK),
                                **common))
    return q.enqueue(ASSEMBLE_FUNCTION, record.id, job_id=record.id, description=f"shape transfer {record.id} assembly",
                     job_timeout=s.job_timeout_s, depends_on=Dependency(jobs=chunks, enqueue_at_front=True),
                     on_failure=Callback(ASSEMBLE_FAILURE_CALLBACK), **common)


def cancel_chunks(queue, record: JobRecord) -> None:
    """Drop the still-queued chunk jobs of a cancelled sequence (running ones stop on the cancel flag)."""
    for c in record.sequence["chunks"]:
        try:
            job = Job.fetch(c["rq_id"], connection=queue.redis)
        except NoSuchJobError:
            continue
        if job.get_status() in ("queued", "deferred", "scheduled"):
            job.cancel()
