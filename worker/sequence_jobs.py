"""The jobs of a sequence (jobstore.sequences): the fit of a target of another topology, one per chunk, the
smoothing, one finish job per chunk, the assembly.

``fit_sequence_target(job_id)`` fits the template to the target once and
stores the fit in the job's inputs (jobstore.sequences.TARGET_FIT_FILE); a
target the template does not fit fails the job with the fit error.

``run_chunk(job_id, index)`` solves the frames of one chunk (its overlap
included) and writes chunks/<index>.npz: the raw result vertices (float64),
the pinned flags and the per-frame reports. ``smooth(job_id)`` runs once
every chunk has finished (RQ depends_on): it blends the overlaps, filters and
locks the pinned feet exactly as solver.sequence.solve.retarget_sequence does,
and writes each chunk's own frames to chunks/smoothed<index>.npy.
``finish(job_id, index)`` pushes those frames out of whatever the filter
moved inside (solver.sequence.solve.resolve_frames, frame by frame, as the
local run) and measures them: chunks/finished<index>.npy and
chunks/finished<index>.json. ``assemble(job_id)`` writes result.glb
(animated), result.npz, result.zip, result.usdc (on the target's own mesh
for a fitted target; for a skinned target under rig_out, solver.rig.delivery,
the GLB and the USD on its own skeleton, the frames measured again as
delivered, and result_vertex.glb, the page's), report.json and energy.json,
and job.json last. So a sequence job gives what
``shape-transfer run --source-frames`` gives, and only the filter and the
writing run on one worker; the solve, the last step and the measures of the
frames run on every idle one.

Every part runs under worker.running.run_job_safely with the sequence's
failure policy (fail_sequence): a part's own error fails the whole job at once
(job.json ``failed``, the stages after it cancelled); a part whose worker died
is retried by RQ like any job.
"""
import io
import json
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from jobstore.inputs import load_job_inputs
from jobstore.records import JobRecord
from jobstore.sequences import (ANIMATED_FIELD, SEQUENCE_RESULT_FORMATS, TARGET_FIT_FILE, VERTEX_GLB,
                                record_chunks, stored_fit, target_file, target_fit_bytes)
from jobstore.settings import Settings
from jobstore.storage import Storage, utcnow
from solver.options import TransferOptions
from solver.sequence.solve import (LOCK_RADIUS_RATIO, FrameReport, SequenceOptions, SequenceProgress, SolvedFrames,
                                   assemble_chunks, resolve_frames, sequence_template, smooth_frames, solve_chunk,
                                   with_sequence_ground)
from solver.io.sequences import sequence_bytes
from solver.rig.carried_rig import source_rig_carrier
from solver.rig.delivery import deliver, skeletal_file, solve_holds, target_rig
from solver.sequence.metrics import contact_frames, frame_quality, summarise, temporal_quality
from solver.registration.target import fit_target, output_frames
from solver.units import character_height, up_vector
from solver.solve.transfer import prepare_template
from worker.jobs import record_abandoned
from worker.progress import ThrottledProgress, publish
from worker.running import Work, fail_sequence, load_watched, open_job, run_job_safely, started

log = logging.getLogger(__name__)


class ChunkProgress(ThrottledProgress):
    """Progress callback of a chunk of sequence job ``parent_id``: its frames done (service.status.sequence_status
    sums them over the chunks), the frame and its iteration; the sequence's cancel flag stops it."""

    def __init__(self, job, parent_id: str, chunk_first: int, interval_s: float):
        super().__init__(job, parent_id, interval_s, {"frames_done": 0, "frame": chunk_first, "iteration": 0,
                                                      "max_iterations": 0, "elapsed_s": 0.0})
        self.first = chunk_first

    def __call__(self, p: SequenceProgress) -> None:
        self.meta.update(frames_done=p.done - self.first, frame=p.frame)
        self.record_step(p)
        self.poll()


def npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def read_npy(storage: Storage, job_id: str, name: str) -> np.ndarray:
    return np.load(io.BytesIO(storage.read_bytes(job_id, name)))


def run_part(job_id: str, label: str, work: Work) -> dict:
    """Run ``work``, one part of sequence job ``job_id`` (``label``: "chunk 2", "smoothing", "finish 2") under
    run_job_safely, timed in the log; its result dict gets ``status``. The first part to run starts the job."""
    opened = open_job(job_id)
    if opened.record.status == "queued":
        opened = started(opened, 1)

    def timed(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
        tic, cpu = time.perf_counter(), time.process_time()
        out = work(settings, storage, job, record)
        log.info("job %s %s: %.2f s, %.2f s of CPU", job_id, label, time.perf_counter() - tic,
                 time.process_time() - cpu)
        return {"status": "finished", **out}
    return run_job_safely(opened, label, timed, fail_sequence)


def _timed(tic: float, cpu: float, job) -> dict:
    """What a part records of itself for the report: wall and CPU seconds since (tic, cpu), its worker."""
    return {"seconds": time.perf_counter() - tic, "cpu_seconds": time.process_time() - cpu,
            "worker": job.worker_name or ""}


def fit_sequence_target(job_id: str) -> dict:
    """Fit the template to the target of another topology of sequence job ``job_id``, once for all its chunks:
    jobstore.sequences.TARGET_FIT_FILE. The record stays queued (its first chunk starts it, as without a fit);
    the job's status shows the ``fitting`` phase while this runs (service.status.sequence_status). A target
    the template does not fit fails the job: a FitError's message carries the fit error."""
    return run_job_safely(open_job(job_id), "target fit", fit_once, fail_sequence)


def fit_once(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
    """The fit of fit_sequence_target, stored; its error measures."""
    check = ChunkProgress(job, record.id, 0, settings.progress_interval_s).poll  # a cancel stops the fit

    def load():
        with storage.inputs_folder(record.id) as folder:
            return load_job_inputs(folder, record, settings.examples_dir, settings.input_limits)[0]
    inputs = load_watched(settings, load, check)  # and the loading before it
    _, target_fit = fit_target(inputs, TransferOptions(**record.options), check=check)
    storage.write_file(record.id, TARGET_FIT_FILE, target_fit_bytes(target_fit))
    return {"status": "fitted", **target_fit.fit.error}


def sequence_inputs(settings: Settings, storage: Storage, record: JobRecord):
    """(inputs, frames, target_fit) of a stored sequence job: load_job_inputs with the fit its fit job
    stored (stored_fit; target_fit None for a target on the template)."""
    with storage.inputs_folder(record.id) as folder:
        inputs, frames = load_job_inputs(folder, record, settings.examples_dir, settings.input_limits)
        inputs, target_fit = stored_fit(folder, inputs)
    return inputs, frames, target_fit


def job_template(inputs, options: TransferOptions, record: JobRecord):
    """The solver's template of a sequence job's inputs, with the sequence's one ground."""
    return sequence_template(prepare_template(inputs.source_rest, inputs.target_rest, inputs.faces,
                                              inputs.segmentation, options), record.sequence["ground"])


def run_chunk(job_id: str, index: int) -> dict:
    """Solve chunk ``index`` of sequence job ``job_id``."""
    def work(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
        tic, cpu = time.perf_counter(), time.process_time()
        chunk = record_chunks(record)[index]
        reporter = ChunkProgress(job, job_id, chunk.first, settings.progress_interval_s)
        reporter.flush()
        inputs, frames, _ = load_watched(settings, lambda: sequence_inputs(settings, storage, record), reporter.poll)
        seq = SequenceOptions(**record.sequence["options"])
        template = job_template(inputs, TransferOptions(**record.options), record)
        solved = solve_chunk(template, frames.frames, chunk, seq, reporter)
        reporter.meta["frames_done"] = chunk.frames
        buf = io.BytesIO()
        np.savez(buf, vertices=solved.vertices, pinned=np.packbits(solved.pinned, axis=1),
                 n_vertices=np.int64(solved.pinned.shape[1]), seconds=np.float64(solved.seconds),
                 reports=np.frombuffer(json.dumps([r.__dict__ for r in solved.reports]).encode(), np.uint8),
                 part=np.frombuffer(json.dumps(_timed(tic, cpu, job)).encode(), np.uint8))
        storage.write_file(job_id, f"chunks/{index}.npz", buf.getvalue())
        reporter.flush()
        return {"chunk": index, "frames": chunk.frames}
    return run_part(job_id, f"chunk {index}", work)


def _load_chunk(storage: Storage, job_id: str, index: int) -> tuple[SolvedFrames, dict]:
    with np.load(io.BytesIO(storage.read_bytes(job_id, f"chunks/{index}.npz"))) as data:
        n = int(data["n_vertices"])
        pinned = np.unpackbits(data["pinned"], axis=1, count=n).astype(bool)
        reports = [FrameReport(**r) for r in json.loads(data["reports"].tobytes().decode())]
        solved = SolvedFrames(vertices=data["vertices"], pinned=pinned, reports=reports,
                              seconds=float(data["seconds"]))
        return solved, json.loads(data["part"].tobytes().decode())


def _raw_frames(storage: Storage, record: JobRecord) -> tuple[np.ndarray, np.ndarray, list]:
    """(raw frames (F, n, 3), pinned (F, n), [(SolvedFrames, part timing) per chunk]) of the chunks' results."""
    seq = SequenceOptions(**record.sequence["options"])
    plan = record_chunks(record)
    loaded = [_load_chunk(storage, record.id, c.index) for c in plan]
    raw, pinned = assemble_chunks(plan, [s for s, _ in loaded], seq)
    return raw, pinned, loaded


def smooth(job_id: str) -> dict:
    """Blend, filter and lock the chunks of sequence job ``job_id`` (they have all finished): each chunk's own
    frames to chunks/smoothed<index>.npy."""
    def work(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
        tic, cpu = time.perf_counter(), time.process_time()
        publish(job, {"phase": "writing"}, job_id)
        # with the fit: the held contacts are put back on the template (solver.sequence.solve.hold_contacts)
        inputs, frames, _ = sequence_inputs(settings, storage, record)
        options = TransferOptions(**record.options)
        raw, pinned, _ = _raw_frames(storage, record)
        # the lock radius of solver.sequence.solve.finish_frames: a fraction of the template's scale
        radius = LOCK_RADIUS_RATIO * character_height(inputs.source_rest, up_vector(options.up))
        out = smooth_frames(raw, frames.frames, pinned, record.sequence["fps"],
                            SequenceOptions(**record.sequence["options"]), radius,
                            job_template(inputs, options, record))
        for c in record_chunks(record):
            storage.write_file(job_id, f"chunks/smoothed{c.index}.npy", npy_bytes(out[c.start:c.stop]))
        storage.write_json(job_id, "chunks/smoothed.json", _timed(tic, cpu, job))
        return {}
    return run_part(job_id, "smoothing", work)


def finish(job_id: str, index: int) -> dict:
    """The frames chunk ``index`` owns, smoothed, pushed out of what they went inside (if the options resolve
    penetrations) and measured (every quality_every-th frame of the sequence): chunks/finished<index>.npy and
    .json."""
    def work(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
        tic, cpu = time.perf_counter(), time.process_time()
        publish(job, {"phase": "measuring"}, job_id)
        chunk = record_chunks(record)[index]
        inputs, frames, _ = sequence_inputs(settings, storage, record)
        options = TransferOptions(**record.options)
        every = SequenceOptions(**record.sequence["options"]).quality_every
        source = frames.frames[chunk.start:chunk.stop]
        part = read_npy(storage, job_id, f"chunks/smoothed{index}.npy")
        template = job_template(inputs, options, record)
        if template.options.resolve_penetrations:
            part = resolve_frames(template, source, part)
        measured = [k - chunk.start for k in range(chunk.start, chunk.stop) if every and k % every == 0]
        quality = frame_quality(inputs.source_rest, inputs.target_rest, inputs.faces, inputs.segmentation.to_json(),
                                source, part, with_sequence_ground(options, record.sequence["ground"]), measured)
        for q in quality:
            q["frame"] += chunk.start  # in the sequence, not the chunk
        storage.write_file(job_id, f"chunks/finished{index}.npy", npy_bytes(part))
        storage.write_json(job_id, f"chunks/finished{index}.json", {"quality": quality, **_timed(tic, cpu, job)})
        return {"chunk": index}
    return run_part(job_id, f"finish {index}", work)


def result_encodings(frames: np.ndarray, faces: np.ndarray, fps: float, visual,
                     formats: tuple[str, ...] = SEQUENCE_RESULT_FORMATS) -> dict[str, bytes]:
    """Every ``formats`` encoding of the (f, n, 3) frames (see sequence_bytes), side by side on
    threads: the assembly runs alone on one worker, and the zip's and the .npz's deflate release the GIL, so an
    idle core shortens it (60 frames of 13.7k vertices: 1.67 s on one thread, 0.91 s on two, the same CPU)."""
    def encoded(fmt: str) -> bytes:
        return sequence_bytes(frames, faces, fps, fmt, visual)
    with ThreadPoolExecutor(min(len(formats), os.cpu_count() or 1)) as pool:
        return dict(zip(formats, pool.map(encoded, formats)))


def rig_delivery(target: tuple[bytes, str], source: tuple[bytes, str] | None, seq: SequenceOptions, inputs,
                 result: np.ndarray, out_frames: np.ndarray, out_faces: np.ndarray, target_fit, holds,
                 settings: Settings):
    """(the solver.rig.delivery.RigTarget, the Delivery) of a sequence job's result on its target's skeleton, or on
    the skinned ``source``'s carried onto a bare target (rig_out 'skeletal'), or None."""
    carry = None if source is None else source_rig_carrier(*source, inputs, target_fit, seq.mesh,
                                                            settings.input_limits)
    rig = target_rig(*target, seq.rig_out, settings.input_limits, carry)
    if rig is None:
        return None
    return rig, deliver(rig.skinned, result, out_frames, out_faces,
                        None if target_fit is None else target_fit.fit.vertices, seq.corrective_tolerance, holds)


def assemble(job_id: str) -> dict:
    """Write the result of sequence job ``job_id`` (its finish jobs have all finished), then its record (a retry
    after that, the chunks removed, runs nothing: run_job_safely)."""
    return run_job_safely(open_job(job_id), "assembly", write_sequence_result, fail_sequence)


def write_sequence_result(settings: Settings, storage: Storage, job, record: JobRecord) -> dict:
    """The assembly's work: result files, report.json and energy.json, then the record finished and the
    chunks' raw results discarded."""
    job_id = record.id

    def phase(name: str) -> None:
        publish(job, {"phase": name}, job_id)
    tic, cpu = time.perf_counter(), time.process_time()
    phase("writing")
    inputs, frames, target_fit = sequence_inputs(settings, storage, record)
    options = TransferOptions(**record.options)
    plan = record_chunks(record)
    raw, pinned, loaded = _raw_frames(storage, record)
    solved = [s for s, _ in loaded]
    result = np.concatenate([read_npy(storage, job_id, f"chunks/finished{c.index}.npy") for c in plan])
    finished = [storage.read_json(job_id, f"chunks/finished{c.index}.json") for c in plan]
    fps = record.sequence["fps"]
    out_frames, out_faces, visual = output_frames(result, inputs, target_fit)
    seq = SequenceOptions(**record.sequence["options"])
    with storage.inputs_folder(job_id) as folder:
        target = target_file(folder, record)
        name = record.files.get(ANIMATED_FIELD)  # a skinned source: its skeleton for a bare target
        source = None if name is None else ((folder / "inputs" / name).read_bytes(), name)
    holds = solve_holds(options, record.sequence["ground"], inputs.target_rest)
    rigged = None if target is None else rig_delivery(target, source, seq, inputs, result, out_frames, out_faces,
                                                      target_fit, holds, settings)
    rig, delivery = rigged or (None, None)
    if delivery is None:
        encodings = result_encodings(out_frames, out_faces, fps, visual)
    else:  # .glb and .usdc on the target's own skeleton, the others (and the page's GLB) its delivered frames
        encodings = result_encodings(delivery.file_frames, out_faces, fps, visual, ("glb", "npz", "zip"))
        storage.write_file(job_id, VERTEX_GLB, encodings["glb"])
        for fmt in ("glb", "usdc"):
            encodings[fmt] = skeletal_file(fmt, rig.data, rig.name, delivery, fps, visual, settings.input_limits)
    for fmt, data in encodings.items():
        storage.write_file(job_id, f"result.{fmt}", data)
    per_frame = [q for f in finished for q in f["quality"]]
    measured = result
    if delivery is not None:  # what a viewer shows is what is measured: the frames the finish jobs measured
        phase("measuring")
        measured = delivery.template_frames
        per_frame = frame_quality(inputs.source_rest, inputs.target_rest, inputs.faces,
                                  inputs.segmentation.to_json(), frames.frames, measured,
                                  with_sequence_ground(options, record.sequence["ground"]),
                                  [q["frame"] for q in per_frame])
    reports = [r.__dict__ for s in solved for r in s.reports]
    warm = [r for r in reports if r["warm"]]
    cold = [r for r in reports if not r["warm"]]
    smoothing = storage.read_json(job_id, "chunks/smoothed.json")
    parts = ([p for _, p in loaded] + [smoothing] + finished)
    assembly = _timed(tic, cpu, job)
    report = {
        "frames": len(result), "fps": fps, "ground": record.sequence["ground"],
        "seconds": sum(p["seconds"] for p in parts) + assembly["seconds"],
        "chunks": [{"index": c.index, "first": c.first, "start": c.start, "stop": c.stop, "worker": p["worker"],
                    "seconds": s.seconds} for c, (s, p) in zip(plan, loaded)],
        # every part's wall and CPU seconds and worker: what runs on one worker (smoothing, assembly) and
        # what on all (chunks, finish)
        "stages": {"chunks": [p for _, p in loaded], "smoothing": smoothing,
                   "finish": [{k: v for k, v in f.items() if k != "quality"} for f in finished],
                   "assembly": assembly},
        "seconds_per_frame": {"cold_mean": float(np.mean([r["seconds"] for r in cold])) if cold else None,
                              "warm_mean": float(np.mean([r["seconds"] for r in warm])) if warm else None},
        "per_frame": reports,
        "quality": {"summary": summarise(per_frame), "per_frame": per_frame,
                    "contact_frames": contact_frames(per_frame),
                    "temporal": temporal_quality(frames.frames, measured, pinned, options.up, raw)},
        "options": record.options, "sequence_options": record.sequence["options"],
        "target_fit": None if target_fit is None else target_fit.report(),
        "rig": None if delivery is None else delivery.skeletal.report()}
    if target_fit is not None:  # the job's status shows the quality: the fit error with it
        report["quality"]["target_fit"] = target_fit.report()
    if delivery is not None:  # and how close the target's skeleton came to the solved frames
        report["quality"]["rig"] = {k: v for k, v in report["rig"].items() if k != "per_frame"}
    storage.write_json(job_id, "report.json", report)
    owned = [r for c, s in zip(plan, solved) for r in s.reports if r.frame >= c.start]  # one per frame
    storage.write_json(job_id, "energy.json", {"iterations": [r.frame for r in owned],
                                               "terms": {"total": [r.final_energy for r in owned]},
                                               "complete": True})
    record = storage.update_record(job_id, status="finished", finished_at=utcnow(),
                                   iterations=int(sum(r["iterations"] for r in reports)),
                                   converged=all(r["converged"] for r in reports))
    if record.status == "finished":
        storage.discard_chunks(job_id)
    return {"status": record.status, "frames": len(result)}


def chunk_abandoned(job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback of a part job (the fit, a chunk, the smoothing, a finish job): its worker died; once out
    of retries, the sequence job fails (worker.jobs.record_failed_attempt)."""
    record_abandoned(job, connection, exc_type, exc_value, traceback)
