"""Sequence jobs: a pose sequence split into chunks that run as RQ jobs in parallel, then one assembly job.

A submission with a ``source_frames`` file (instead of ``source_pose``), a
``source_animated`` file (a skinned, animated glTF instead of ``source_rest`` and
``source_pose``: solver.io.skinning; ``segmentation`` or a ``joint_parts`` JSON
optional), or ``example=<name>`` of a bundled sequence
(examples/sequences/<name>/), is a sequence job. It is validated whole before anything is queued (every frame's
vertex count, the template, the options), then

- for a target of another topology than the source's, one job ``<id>_fit``
  (worker.sequence_jobs.fit_sequence_target) fits the template to it once
  and stores the fit in the job's inputs (TARGET_FIT_FILE); every chunk
  depends on it (RQ ``depends_on``) and reads it (stored_fit);
- the chunks of solver.sequence.solve.chunk_plan (a function of the frame count and
  the sequence options only, so the result never depends on how many workers
  happen to run) are enqueued as RQ jobs ``<id>_chunk<k>``
  (worker.sequence_jobs.run_chunk); any idle worker takes one;
- one job ``<id>_smooth`` (worker.sequence_jobs.smooth) depends on all of
  them (RQ ``depends_on``): it blends the chunks' overlaps, filters the
  trajectories and locks the pinned feet (the filter needs every frame);
- then one job per chunk, ``<id>_finish<k>`` (worker.sequence_jobs.finish),
  depending on it: the frames chunk k owns pushed out of whatever the filter
  moved inside, and measured. They are the per-frame part of the finishing,
  so it runs on every idle worker, not on one;
- one job with the service's id (worker.sequence_jobs.assemble) depends on
  the finish jobs: it writes result.glb (animated), result.npz, result.zip
  and result.usdc (time-sampled points), on the target's own mesh for a
  fitted target (its UVs, material and texture kept in the GLB), and the report.

Where a sequence job stands (its progress summed over the chunks) is
service.status.sequence_status.
"""
import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from pydantic import ValidationError
from rq import Callback, Retry
from rq.job import Dependency, Job

from solver.errors import InputError, field_error
from solver.registration.carry import CarryMap
from solver.registration.template_fit import TemplateFit
from solver.registration.target import TargetFit, own_pieces
from solver.io.transfer_inputs import TransferInputs
from solver.sequence.solve import Chunk, SequenceOptions, chunk_plan, sequence_ground
from solver.io.sequences import animated_glb
from solver.limits import DEFAULT_LIMITS, InputLimits, loads_json, renamed

from jobstore.inputs import load_job_inputs
from jobstore.queue import cancel_queued
from jobstore.records import JobRecord

FRAMES_FIELD = "source_frames"
ANIMATED_FIELD = "source_animated"
SEQUENCE_TEXT = "sequence"
CHUNK_FUNCTION = "worker.sequence_jobs.run_chunk"
SMOOTH_FUNCTION = "worker.sequence_jobs.smooth"
FINISH_FUNCTION = "worker.sequence_jobs.finish"
FIT_FUNCTION = "worker.sequence_jobs.fit_sequence_target"
FIT_SUFFIX = "_fit"
# the fit of the template to a target of another topology, stored by the fit job for the chunks and the assembly
TARGET_FIT_FILE = "inputs/target_fit.npz"
ASSEMBLE_FUNCTION = "worker.sequence_jobs.assemble"
CHUNK_FAILURE_CALLBACK = "worker.sequence_jobs.chunk_abandoned"
ASSEMBLE_FAILURE_CALLBACK = "worker.jobs.record_abandoned"
SEQUENCE_RESULT_FORMATS = ("glb", "npz", "zip", "usdc")
# a result delivered on the target's skeleton keeps its frames as vertex animation here too (the studio page
# steps through the frames of a morph-target GLB; GET result.glb?rig=vertex)
VERTEX_GLB = "result_vertex.glb"


def chunk_job_id(job_id: str, index: int) -> str:
    return f"{job_id}_chunk{index}"


def fit_job_id(job_id: str) -> str:
    return f"{job_id}{FIT_SUFFIX}"


def smooth_job_id(job_id: str) -> str:
    return f"{job_id}_smooth"


def finish_job_id(job_id: str, index: int) -> str:
    return f"{job_id}_finish{index}"


def part_job_ids(record: JobRecord) -> list[str]:
    """The RQ ids of every job of a sequence but its assembly, in queue order: the fit (if any), the chunks, the
    smoothing, the finish jobs."""
    chunks, fit = record.sequence["chunks"], record.sequence.get("fit")
    return ([fit["rq_id"]] if fit else []) + [c["rq_id"] for c in chunks] + [smooth_job_id(record.id)] + [
        finish_job_id(record.id, c["index"]) for c in chunks]


def sequence_part(rq_id: str) -> tuple[str, bool]:
    """(the sequence job's id, whether ``rq_id`` is one of its parts: the fit, a chunk, the smoothing, a finish
    job) of an RQ job id."""
    for suffix in ("_chunk", FIT_SUFFIX, "_smooth", "_finish"):
        job_id, found, _ = rq_id.partition(suffix)
        if found:
            return job_id, True
    return rq_id, False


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
        raise field_error(exc, SEQUENCE_TEXT) from None


def target_fit_bytes(target_fit: TargetFit) -> bytes:
    """TARGET_FIT_FILE's content: a sequence job's fit of the template to its target (solver.registration.target), for
    every chunk and the assembly to read (stored_fit) instead of fitting again."""
    buf = io.BytesIO()
    w = target_fit.where
    np.savez(buf, vertices=target_fit.fit.vertices, seconds=np.float64(target_fit.fit.seconds),
             error=np.frombuffer(json.dumps(target_fit.fit.error).encode(), np.uint8), face=w.face, bary=w.bary,
             offset=w.offset, faces=target_fit.faces)
    return buf.getvalue()


def stored_fit(folder: Path, inputs: TransferInputs) -> tuple[TransferInputs, TargetFit | None]:
    """fit_target's answer for a stored sequence job's ``inputs`` (jobstore.inputs.load_job_inputs) from the fit its fit
    job stored in ``folder`` (TARGET_FIT_FILE); inputs of a target on the template come back as they are."""
    if not inputs.other_topology:
        return inputs, None
    with np.load(folder / TARGET_FIT_FILE, allow_pickle=False) as data:
        fit = TemplateFit(data["vertices"], json.loads(data["error"].tobytes().decode()), float(data["seconds"]))
        where = CarryMap(data["face"], data["bary"], data["offset"])
        # as fit_target: the template's own mesh split along UV seams is carried exactly, with no pieces placed
        pieces = () if fit.error.get("seam_split") else own_pieces(inputs, where)
        target_fit = TargetFit(fit, where, data["faces"], *pieces)
    return replace(inputs, target_rest=fit.vertices), target_fit


def source_frames_glb(folder: Path, record: JobRecord, examples_dir: Path, limits: InputLimits = DEFAULT_LIMITS) -> bytes:
    """The source frames of a stored sequence job as an animated GLB (frame 0 the base, frame k morph target k-1,
    at the job's fps: what result.glb is for the result), for a viewer to play the two in step."""
    inputs, frames = load_job_inputs(folder, record, examples_dir, limits)
    return animated_glb(frames.frames, inputs.faces, record.sequence["fps"])


def sequence_record(job_id: str, staging: Path, form, owner, options, created_at, examples_dir: Path,
                    example: str | None = None, limits: InputLimits = DEFAULT_LIMITS) -> JobRecord:
    """The validated JobRecord of a sequence submission (its files of one solver.io.inputs.INPUT_KINDS kind, or
    ``example``, a bundled sequence's name); InputError naming the field otherwise."""
    seq = resolve_sequence_options(form.text.get(SEQUENCE_TEXT))
    record = JobRecord(id=job_id, owner=owner, created_at=created_at, example=example, files=form.files,
                       uploaded_names=form.uploaded_names, options=options.model_dump(mode="json"),
                       kind="sequence", sequence={"options": seq.model_dump(mode="json")})  # read as the job will
    if seq.rig_out == "skeletal":  # refused now, not after the solve
        check_rig_target(staging, record, limits)
    inputs, frames = load_job_inputs(staging, record, examples_dir, limits, seq.fps)
    ground = sequence_ground(frames.frames, options)
    fps = float(seq.fps or frames.fps or 30.0)
    plan = chunk_plan(len(frames.frames), seq)
    record.sequence = {"frames": len(frames.frames), "fps": fps, "ground": ground,
                       "options": seq.model_dump(mode="json"),
                       "chunks": [{"index": c.index, "first": c.first, "start": c.start, "stop": c.stop,
                                   "rq_id": chunk_job_id(job_id, c.index)} for c in plan]}
    if frames.read is not None:  # a skinned source: what was read of it, its warnings (a still animation)
        record.sequence["source_read"] = frames.read
    if inputs.other_topology:  # fitted once, by its own job, before any chunk (enqueue_sequence)
        record.sequence["fit"] = {"rq_id": fit_job_id(job_id)}
    return record


def target_file(folder: Path, record: JobRecord) -> tuple[bytes, str] | None:
    """(bytes, name) of a sequence job's uploaded target_rest in its inputs ``folder``, the file a skeletal result
    is written into; None for a bundled example."""
    name = record.files.get("target_rest") if record.example is None else None
    return None if name is None else ((folder / "inputs" / name).read_bytes(), name)


def check_rig_target(folder: Path, record: JobRecord, limits: InputLimits = DEFAULT_LIMITS) -> None:
    """InputError unless the job's target can take its result on its own skeleton (rig_out 'skeletal')."""
    from solver.rig.delivery import target_rig
    target = target_file(folder, record)
    if target is None:
        raise InputError(f"{SEQUENCE_TEXT}.rig_out", "'skeletal' puts the result on the target's own skeleton: "
                                                     "upload target_rest, a skinned glTF/GLB")
    if ANIMATED_FIELD in record.files:
        return  # a target with no skin of its own takes the skinned source's, carried (solver.rig.carried_rig)
    try:
        target_rig(*target, "skeletal", limits)
    except InputError as exc:
        raise renamed(exc, "target_rest") from None


def record_chunks(record: JobRecord) -> list[Chunk]:
    return [Chunk(c["index"], c["first"], c["start"], c["stop"]) for c in record.sequence["chunks"]]


def enqueue_sequence(queue, record: JobRecord) -> Job:
    """Enqueue the fit of the template to a target of another topology (if any), the chunk jobs that depend on
    it, the smoothing that depends on them all, the finish jobs that depend on it and the assembly that depends
    on them (each stage after the chunks at the queue's front once the one before has finished, so a started
    sequence ends before the next in the queue starts); returns the assembly job."""
    s, q = queue.settings, queue.queue
    common = dict(result_ttl=s.result_ttl_s, failure_ttl=s.failure_ttl_s, job_timeout=s.job_timeout_s,
                  retry=Retry(max=s.retries) if s.retries else None)
    part = dict(on_failure=Callback(CHUNK_FAILURE_CALLBACK), **common)
    fit = None
    if record.sequence.get("fit"):  # the chunks wait for the one fit of the template to the target
        fit = q.enqueue(FIT_FUNCTION, record.id, job_id=record.sequence["fit"]["rq_id"],
                        description=f"shape transfer {record.id} target fit", **part)
    chunks, finishes = record.sequence["chunks"], []
    solved = [q.enqueue(CHUNK_FUNCTION, record.id, c["index"], job_id=c["rq_id"],
                        description=f"shape transfer {record.id} chunk {c['index']}", depends_on=fit, **part)
              for c in chunks]
    smoothed = q.enqueue(SMOOTH_FUNCTION, record.id, job_id=smooth_job_id(record.id),
                         description=f"shape transfer {record.id} smoothing",
                         depends_on=Dependency(jobs=solved, enqueue_at_front=True), **part)
    for c in chunks:
        finishes.append(q.enqueue(FINISH_FUNCTION, record.id, c["index"],
                                  job_id=finish_job_id(record.id, c["index"]),
                                  description=f"shape transfer {record.id} finish {c['index']}",
                                  depends_on=Dependency(jobs=[smoothed], enqueue_at_front=True), **part))
    return q.enqueue(ASSEMBLE_FUNCTION, record.id, job_id=record.id, description=f"shape transfer {record.id} assembly",
                     depends_on=Dependency(jobs=finishes, enqueue_at_front=True),
                     on_failure=Callback(ASSEMBLE_FAILURE_CALLBACK), **common)


def cancel_parts(redis, record: JobRecord) -> None:
    """Drop the parts of a cancelled or failed sequence that have not started (running ones stop on the cancel
    flag or finish): a failed part leaves the stages after it waiting for ever. Not the assembly: a reader that
    sees it cancelled settles the job as cancelled, so a failure records its reason first (cancel_queued after)."""
    for rq_id in part_job_ids(record):
        cancel_queued(redis, rq_id)
