"""The jobs of a sequence (jobstore.sequences): the fit of a target of another topology, one per chunk, then the
assembly.

``fit_sequence_target(job_id)`` fits the template to the target once and
stores the fit in the job's inputs (jobstore.sequences.TARGET_FIT_FILE); a
target the template does not fit fails the job with the fit error.

``run_chunk(job_id, index)`` solves the frames of one chunk (its overlap
included) and writes chunks/<index>.npz: the raw result vertices (float64),
the pinned flags and the per-frame reports. ``assemble(job_id)`` runs once
every chunk has finished (RQ depends_on): it blends the overlaps, filters,
locks the pinned feet exactly as solver.sequence.solve.retarget_sequence does, so a
sequence job gives what ``shape-transfer run --source-frames`` gives, then
measures every frame and writes result.glb (animated), result.npz,
result.zip, result.usdc, report.json and energy.json, and job.json last.

A chunk's own error fails the whole job at once (job.json ``failed``, the
assembly cancelled); a chunk whose worker died is retried by RQ like any job.
"""
import io
import json
import logging
import time

import numpy as np
from rq.exceptions import NoSuchJobError
from rq.job import Job
from rq.timeouts import JobTimeoutException

from jobstore.queue import LOST
from jobstore.records import TERMINAL
from jobstore.sequences import (SEQUENCE_RESULT_FORMATS, TARGET_FIT_FILE, load_sequence_inputs, record_chunks,
                                stored_fit, target_fit_bytes)
from jobstore.storage import Storage, utcnow
from solver.options import TransferOptions
from solver.sequence.solve import (FrameReport, SequenceOptions, SequenceProgress, SolvedFrames, assemble_chunks,
                             finish_frames, sequence_template, solve_chunk)
from solver.io.sequences import sequence_bytes
from solver.sequence.metrics import frame_quality, summarise, temporal_quality
from solver.fit.target import fit_target, output_frames
from solver.fit.transfer import prepare_template
from worker.jobs import open_job, record_abandoned
from worker.progress import JobCancelled, JobLost, publish

log = logging.getLogger(__name__)


class ChunkProgress:
    """Progress callback of a chunk: frames done in job.meta at most every progress_interval_s; cancel checks."""

    def __init__(self, job: Job, parent_id: str, chunk_first: int, interval_s: float):
        self.job, self.parent_id, self.first, self.interval_s = job, parent_id, chunk_first, interval_s
        self._last = 0.0
        self.meta = {"frames_done": 0, "frame": chunk_first, "iteration": 0, "max_iterations": 0, "elapsed_s": 0.0}

    def __call__(self, p: SequenceProgress) -> None:
        self.meta.update(frames_done=p.done - self.first, frame=p.frame, iteration=p.iteration,
                         max_iterations=p.max_iterations, elapsed_s=p.elapsed,
                         energies={k: float(v) for k, v in p.energies.items()})
        if time.monotonic() - self._last >= self.interval_s:
            self.flush()

    def flush(self) -> None:
        self._last = time.monotonic()
        publish(self.job, dict(self.meta), self.parent_id)


def _fail(storage: Storage, job, job_id: str, reason: str, waiting: tuple[str, ...] = ()) -> None:
    """Fail sequence job ``job_id`` for ``reason``; cancel its assembly (it would wait forever) and the RQ jobs
    ``waiting`` on the failed one."""
    storage.update_record(job_id, status="failed", finished_at=utcnow(), error=reason)
    for rq_id in (*waiting, job_id):
        try:
            Job.fetch(rq_id, connection=job.connection).cancel()
        except NoSuchJobError:
            pass


def fit_sequence_target(job_id: str) -> dict:
    """Fit the template to the target of another topology of sequence job ``job_id``, once for all its chunks:
    jobstore.sequences.TARGET_FIT_FILE. The record stays queued (its first chunk starts it, as without a fit);
    the job's status shows the ``fitting`` phase while this runs (service.status.sequence_status)."""
    settings, storage, job, record = open_job(job_id)
    if record.status in TERMINAL:
        return {"status": record.status}
    try:
        with storage.inputs_folder(job_id) as folder:
            inputs, _ = load_sequence_inputs(folder, record, settings.examples_dir, settings.input_limits)
        _, target_fit = fit_target(inputs, TransferOptions(**record.options))
        storage.write_file(job_id, TARGET_FIT_FILE, target_fit_bytes(target_fit))
    except Exception as exc:  # a FitError's message carries the fit error
        job.retries_left = 0
        reason = (f"target fit timed out after {settings.job_timeout_s} s (job_timeout_s)"
                  if isinstance(exc, JobTimeoutException) else f"{type(exc).__name__}: {exc}")
        _fail(storage, job, job_id, reason, tuple(c["rq_id"] for c in record.sequence["chunks"]))
        raise
    return {"status": "fitted", **target_fit.fit.error}


def run_chunk(job_id: str, index: int) -> dict:
    """Solve chunk ``index`` of sequence job ``job_id``."""
    settings, storage, job, record = open_job(job_id)
    if record.status == "queued":
        record = storage.update_record(job_id, status="running", started_at=utcnow(), attempts=1,
                                       worker=job.worker_name, error=None)
    if record.status in TERMINAL:  # failed or cancelled by another chunk meanwhile
        return {"status": record.status}
    chunk = record_chunks(record)[index]
    reporter = ChunkProgress(job, job_id, chunk.first, settings.progress_interval_s)
    try:
        reporter.flush()
        with storage.inputs_folder(job_id) as folder:
            inputs, frames = load_sequence_inputs(folder, record, settings.examples_dir, settings.input_limits)
            inputs, _ = stored_fit(folder, inputs)
        options = TransferOptions(**record.options)
        seq = SequenceOptions(**record.sequence["options"])
        template = sequence_template(prepare_template(inputs.source_rest, inputs.target_rest, inputs.faces,
                                                      inputs.segmentation, options), record.sequence["ground"])
        solved = solve_chunk(template, frames.frames, chunk, seq, reporter)
        reporter.meta["frames_done"] = chunk.frames
        buf = io.BytesIO()
        np.savez(buf, vertices=solved.vertices, pinned=np.packbits(solved.pinned, axis=1),
                 n_vertices=np.int64(solved.pinned.shape[1]), seconds=np.float64(solved.seconds),
                 reports=np.frombuffer(json.dumps([r.__dict__ for r in solved.reports]).encode(), np.uint8),
                 worker=np.frombuffer((job.worker_name or "").encode(), np.uint8))
        storage.write_file(job_id, f"chunks/{index}.npz", buf.getvalue())
        reporter.flush()
    except JobCancelled:
        storage.update_record(job_id, status="cancelled", finished_at=utcnow())
        return {"status": "cancelled"}
    except JobLost:
        _fail(storage, job, job_id, f"chunk {index}: {LOST}")
        return {"status": "failed"}
    except Exception as exc:
        job.retries_left = 0
        reason = (f"chunk {index} timed out after {settings.job_timeout_s} s (job_timeout_s)"
                  if isinstance(exc, JobTimeoutException) else f"chunk {index}: {type(exc).__name__}: {exc}")
        _fail(storage, job, job_id, reason)
        raise
    return {"status": "finished", "chunk": index, "frames": chunk.frames}


def _load_chunk(storage: Storage, job_id: str, index: int) -> tuple[SolvedFrames, str]:
    with np.load(io.BytesIO(storage.read_bytes(job_id, f"chunks/{index}.npz"))) as data:
        n = int(data["n_vertices"])
        pinned = np.unpackbits(data["pinned"], axis=1, count=n).astype(bool)
        reports = [FrameReport(**r) for r in json.loads(data["reports"].tobytes().decode())]
        solved = SolvedFrames(vertices=data["vertices"], pinned=pinned, reports=reports,
                              seconds=float(data["seconds"]))
        return solved, data["worker"].tobytes().decode()


def assemble(job_id: str) -> dict:
    """Blend, filter, lock and write the result of sequence job ``job_id`` (its chunks have all finished)."""
    settings, storage, job, record = open_job(job_id)
    if record.status in ("cancelled", "failed", "finished"):  # finished: a retry after the chunks were removed
        return {"status": record.status}

    def phase(name: str) -> None:
        publish(job, {"phase": name}, job_id)
    try:
        tic = time.perf_counter()
        phase("writing")
        with storage.inputs_folder(job_id) as folder:
            inputs, frames = load_sequence_inputs(folder, record, settings.examples_dir, settings.input_limits)
            inputs, target_fit = stored_fit(folder, inputs)
        V_sr, V_tr, F, seg = inputs.source_rest, inputs.target_rest, inputs.faces, inputs.segmentation
        options = TransferOptions(**record.options)
        seq = SequenceOptions(**record.sequence["options"])
        plan = record_chunks(record)
        loaded = [_load_chunk(storage, job_id, c.index) for c in plan]
        solved = [s for s, _ in loaded]
        raw, pinned = assemble_chunks(plan, solved, seq)
        template = sequence_template(prepare_template(V_sr, V_tr, F, seg, options), record.sequence["ground"])
        fps = record.sequence["fps"]
        result = finish_frames(raw, frames.frames, pinned, fps, seq, template)
        out_frames, out_faces, visual = output_frames(result, inputs, target_fit)
        for fmt in SEQUENCE_RESULT_FORMATS:
            storage.write_file(job_id, f"result.{fmt}", sequence_bytes(out_frames, out_faces, fps, fmt, visual))
        phase("measuring")
        seq_options = options.model_copy(update={"ground": "none" if record.sequence["ground"] is None
                                                 else record.sequence["ground"]})
        measured = list(range(0, len(result), seq.quality_every)) if seq.quality_every else []
        per_frame = frame_quality(V_sr, V_tr, F, seg.to_json(), frames.frames, result, seq_options, measured)
        reports = [r.__dict__ for s in solved for r in s.reports]
        warm = [r for r in reports if r["warm"]]
        cold = [r for r in reports if not r["warm"]]
        report = {
            "frames": len(result), "fps": fps, "ground": record.sequence["ground"],
            "seconds": sum(s.seconds for s in solved) + time.perf_counter() - tic,
            "chunks": [{"index": c.index, "first": c.first, "start": c.start, "stop": c.stop, "worker": w,
                        "seconds": s.seconds} for c, (s, w) in zip(plan, loaded)],
            "seconds_per_frame": {"cold_mean": float(np.mean([r["seconds"] for r in cold])) if cold else None,
                                  "warm_mean": float(np.mean([r["seconds"] for r in warm])) if warm else None},
            "per_frame": reports,
            "quality": {"summary": summarise(per_frame), "per_frame": per_frame,
                        "temporal": temporal_quality(frames.frames, result, pinned, options.up, raw)},
            "options": record.options, "sequence_options": record.sequence["options"],
            "target_fit": None if target_fit is None else target_fit.report()}
        if target_fit is not None:  # the job's status shows the quality: the fit error with it
            report["quality"]["target_fit"] = target_fit.report()
        storage.write_json(job_id, "report.json", report)
        owned = [r for c, s in zip(plan, solved) for r in s.reports if r.frame >= c.start]  # one per frame
        storage.write_json(job_id, "energy.json", {"iterations": [r.frame for r in owned],
                                                   "terms": {"total": [r.final_energy for r in owned]},
                                                   "complete": True})
    except JobCancelled:
        storage.update_record(job_id, status="cancelled", finished_at=utcnow())
        return {"status": "cancelled"}
    except JobLost:
        storage.update_record(job_id, status="failed", finished_at=utcnow(), error=LOST)
        return {"status": "failed"}
    except Exception as exc:
        job.retries_left = 0
        storage.update_record(job_id, status="failed", finished_at=utcnow(), error=f"{type(exc).__name__}: {exc}")
        raise
    record = storage.update_record(job_id, status="finished", finished_at=utcnow(),
                                   iterations=int(sum(r["iterations"] for r in reports)),
                                   converged=all(r["converged"] for r in reports))
    if record.status == "finished":
        storage.discard_chunks(job_id)
    return {"status": record.status, "frames": len(result)}


def chunk_abandoned(job: Job, connection, exc_type, exc_value, traceback) -> None:
    """RQ failure callback of a chunk job: its worker died; once out of retries, the sequence job fails
    (worker.jobs.record_failed_attempt)."""
    record_abandoned(job, connection, exc_type, exc_value, traceback)
