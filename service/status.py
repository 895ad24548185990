"""Where a job stands, from its durable record (storage) and its live RQ job (Redis).

The record wins once it is terminal (finished, failed, cancelled): that is
what survives Redis. Before that, RQ's status and job.meta tell queued,
running or retrying and the progress. A terminal status that only RQ knows
(RQ failed the job, or Redis has forgotten it, so it can never finish) is
written to job.json before it is answered, so no later answer can differ:
a terminal answer is never reversed (jobstore.records.JobRecord.advanced).

A sequence job's progress is per frame: the clip's frames solved so far, each
counted once by the chunk that owns it (a chunk's warm-up frames, those it
solves again before its own, count for nothing), out of the clip's frames;
once every frame is solved, the finishing parts done (the smoothing, one finish
job per chunk, the assembly) out of all of them.
"""
from rq.exceptions import NoSuchJobError
from rq.job import Job

from jobstore.inputs import NAIVE_FIELD, iteration_cap
from jobstore.queue import LOST, WAITING_STATES
from jobstore.records import MESH_FIELDS, TERMINAL, JobRecord, ProgressMeta
from jobstore.sequences import finish_job_id, smooth_job_id
from jobstore.storage import Storage, utcnow
from service.schemas import JobLinks, JobStatus, Progress

_RQ_TO_STATUS = {**dict.fromkeys(WAITING_STATES, "queued"), "started": "running", "finished": "finished",
                 "failed": "failed", "stopped": "cancelled", "canceled": "cancelled"}


def job_links(job_id: str, naive: bool = False) -> JobLinks:
    """The links of a one-pose job; ``naive``: its inputs include the bundled case's naive transfer."""
    base = f"/v1/jobs/{job_id}"
    names = (*MESH_FIELDS, NAIVE_FIELD) if naive else MESH_FIELDS
    return JobLinks(self=base, events=f"{base}/events", energy=f"{base}/energy", result_glb=f"{base}/result.glb",
                    result_obj=f"{base}/result.obj", result_ply=f"{base}/result.ply", result_usdc=f"{base}/result.usdc",
                    highlights=f"{base}/highlights", report=f"{base}/report.json", snapshots=f"{base}/snapshots",
                    contacts=f"{base}/contacts",
                    inputs={name: f"{base}/inputs/{name}.glb" for name in names})


def _rq_error(job: Job) -> str:
    result = job.latest_result()
    text = (result.exc_string if result is not None else None) or "failed"
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else "failed"


def _progress(meta: ProgressMeta) -> Progress:
    fraction = meta.iteration / meta.max_iterations if meta.max_iterations else 0.0
    eta = meta.elapsed_s / meta.iteration * (meta.max_iterations - meta.iteration) if meta.iteration else None
    return Progress(phase=meta.phase, iteration=meta.iteration, max_iterations=meta.max_iterations,
                    fraction=round(fraction, 4), elapsed_s=round(meta.elapsed_s, 3),
                    eta_s=None if eta is None else round(eta, 3))


def settle(storage: Storage, record: JobRecord, status: str, error: str | None) -> JobRecord:
    """Write terminal ``status`` that the queue reports to job.json before it is answered; the record as it
    stands after (a worker may have settled it first: then that is the answer)."""
    changes = {"status": status, "error": error, "finished_at": utcnow()}
    return storage.update_record(record.id, **changes) or record.model_copy(update=changes)  # None: purged


def live_status(record: JobRecord, rq_state: str | None) -> str:
    """The status of a job whose record is not terminal, from RQ's state of it: a job RQ has queued again
    after a worker took it is ``retrying``; RQ's ``finished`` counts once job.json (written first) says so."""
    if rq_state in WAITING_STATES:
        return "retrying" if record.status in ("running", "retrying") else "queued"
    status = _RQ_TO_STATUS.get(rq_state or "", "queued")
    return "running" if status == "finished" else status


def job_status(record: JobRecord, rq_job: Job | None, storage: Storage, cancel_requested: bool = False) -> JobStatus:
    """The JobStatus of one job (reads Redis via rq_job and, once finished, the report in storage)."""
    status, error, progress, energies, position = record.status, record.error, None, None, None
    if status not in TERMINAL:
        if rq_job is None:
            return job_status(settle(storage, record, "failed", LOST), None, storage)
        status = live_status(record, rq_job.get_status(refresh=False))
        if status in TERMINAL:
            reason = (record.error or _rq_error(rq_job)) if status == "failed" else None
            return job_status(settle(storage, record, status, reason), None, storage)
        if status == "queued":
            position = rq_job.get_position()
        raw = rq_job.meta.get("progress")
        if raw and status == "running":
            meta = ProgressMeta.model_validate(raw)
            progress, energies = _progress(meta), meta.energies or None
    quality, groups, ground = None, None, None
    if status == "finished":
        report = storage.read_json(record.id, "report.json") or {}
        quality, groups, ground = report.get("quality"), report.get("contact_groups"), report.get("ground")
        energies = report.get("final_energies")
        n = record.iterations or 0
        seconds = report.get("seconds", 0.0)
        progress = Progress(phase="done", iteration=n, max_iterations=iteration_cap(record) or n,
                            fraction=1.0, elapsed_s=round(seconds, 3), eta_s=0.0)
    return JobStatus(id=record.id, status=status, created_at=record.created_at, started_at=record.started_at,
                     finished_at=record.finished_at, example=record.example,
                     uploaded_names=record.uploaded_names, attempts=record.attempts,
                     max_attempts=record.max_attempts, worker=record.worker, queue_position=position,
                     progress=progress, energies=energies, error=error,
                     cancel_requested=cancel_requested and status not in TERMINAL,
                     iterations=record.iterations, converged=record.converged, quality=quality,
                     options=record.options, links=job_links(record.id, naive=record.example is not None),
                     from_job=record.from_job,
                     contact_groups=groups, ground=ground)


def _fetch(redis, job_id: str) -> Job | None:
    try:
        return Job.fetch(job_id, connection=redis)
    except NoSuchJobError:
        return None


def sequence_status(record: JobRecord, queue, storage: Storage, cancel_requested: bool = False) -> JobStatus:
    """The JobStatus of a sequence job: progress summed over its chunks, in frames."""
    chunks = record.sequence["chunks"]
    total = sum(c["stop"] - c["start"] for c in chunks)  # the clip's frames
    parts_done = parts = None
    status, error, progress, energies, quality = record.status, record.error, None, None, None
    if status not in TERMINAL:
        assembly = _fetch(queue.redis, record.id)
        if assembly is None:
            return sequence_status(settle(storage, record, "failed", LOST), queue, storage)
        else:
            done, elapsed, phase, started, solved = 0, 0.0, "loading", False, True
            for c in chunks:
                job = _fetch(queue.redis, c["rq_id"])
                state = job.get_status(refresh=False) if job is not None else None
                meta = (job.meta.get("progress") if job is not None else None) or {}
                if state == "finished":
                    done += c["stop"] - c["start"]
                else:  # frames_done counts from the chunk's first frame, its warm-up included
                    done += max(0, meta.get("frames_done", 0) - (c["start"] - c["first"]))
                    solved = False
                if state in ("started", "finished"):
                    started = True
                elapsed = max(elapsed, meta.get("elapsed_s", 0.0))
                if meta.get("energies"):
                    energies = meta["energies"]
            a_state = assembly.get_status(refresh=False)
            fit = _fetch(queue.redis, record.sequence["fit"]["rq_id"]) if record.sequence.get("fit") else None
            if fit is not None and fit.get_status(refresh=False) == "started":  # before any chunk can start
                phase, status = "fitting", "running"
            elif a_state == "started":
                phase = (assembly.meta.get("progress") or {}).get("phase", "writing")
                status, parts_done, parts = "running", len(chunks) + 1, len(chunks) + 2
            elif started:
                phase, status = "solving", "running"
                if solved:
                    phase, parts_done, parts = finishing(queue.redis, record)
            else:
                status = live_status(record, a_state)
                if status in TERMINAL:
                    reason = (record.error or _rq_error(assembly)) if status == "failed" else None
                    return sequence_status(settle(storage, record, status, reason), queue, storage)
            eta = elapsed / done * (total - done) if done else None
            progress = Progress(phase=phase, iteration=done, max_iterations=total,
                                fraction=round(done / total, 4) if total else 0.0, elapsed_s=round(elapsed, 3),
                                eta_s=None if eta is None else round(eta, 3), frames_done=done, frames=total,
                                parts_done=parts_done, parts=parts)
    if status == "finished":
        report = storage.read_json(record.id, "report.json") or {}
        quality = report.get("quality")
        seconds = report.get("seconds", 0.0)
        progress = Progress(phase="done", iteration=total, max_iterations=total, fraction=1.0,
                            elapsed_s=round(seconds, 3), eta_s=0.0, frames_done=total, frames=total)
    return JobStatus(id=record.id, status=status, created_at=record.created_at, started_at=record.started_at,
                     finished_at=record.finished_at, example=record.example,
                     uploaded_names=record.uploaded_names, attempts=record.attempts,
                     max_attempts=record.max_attempts, worker=record.worker, queue_position=None, progress=progress,
                     energies=energies, error=error,
                     cancel_requested=cancel_requested and status not in TERMINAL, iterations=record.iterations,
                     converged=record.converged, quality=quality, options=record.options,
                     links=sequence_links(record.id), kind="sequence", frames=record.sequence["frames"],
                     fps=record.sequence["fps"], ground=record.sequence.get("ground"),
                     source_read=record.sequence.get("source_read"))


def finishing(redis, record: JobRecord) -> tuple[str, int, int]:
    """(phase, parts done, parts) of sequence job ``record`` once its chunks are solved, before its assembly
    starts: ``writing`` while they are smoothed, ``measuring`` while its finish jobs run (jobstore.sequences);
    the parts are the smoothing, one finish job per chunk and the assembly."""
    smoothing = _fetch(redis, smooth_job_id(record.id))
    if smoothing is None or smoothing.get_status(refresh=False) != "finished":
        return "writing", 0, len(record.sequence["chunks"]) + 2
    finishes = [_fetch(redis, finish_job_id(record.id, c["index"])) for c in record.sequence["chunks"]]
    done = sum(1 for f in finishes if f is not None and f.get_status(refresh=False) == "finished")
    return "measuring", 1 + done, len(finishes) + 2


def sequence_links(job_id: str):
    links = job_links(job_id)
    base = f"/v1/jobs/{job_id}"
    inputs = {name: f"{base}/inputs/{name}.glb" for name in ("source_rest", "source_frames", "target_rest")}
    return links.model_copy(update={"result_obj": None, "result_ply": None, "result_npz": f"{base}/result.npz",
                                    "result_zip": f"{base}/result.zip", "contacts": None, "inputs": inputs})
