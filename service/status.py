"""Where a job stands, from its durable record (storage) and its live RQ job (Redis).

The record wins once it is terminal (finished, failed, cancelled): that is
what survives Redis. Before that, RQ's status and job.meta tell queued or
running and the progress; a job Redis has forgotten without a terminal
record can never finish, so it is reported failed with that reason.

A sequence job's progress is per frame: the frames solved so far by all its
chunks (their overlap frames included) out of all the frames the chunks solve.
"""
from rq.exceptions import NoSuchJobError
from rq.job import Job

from jobstore.inputs import iteration_cap
from jobstore.records import MESH_FIELDS, TERMINAL, JobRecord, ProgressMeta
from jobstore.storage import Storage
from service.schemas import JobLinks, JobStatus, Progress

_RQ_TO_STATUS = {"queued": "queued", "deferred": "queued", "scheduled": "queued", "started": "running",
                 "finished": "finished", "failed": "failed", "stopped": "cancelled", "canceled": "cancelled"}
LOST = "the queue has no record of this unfinished job (Redis was reset or its record expired); submit it again"


def job_links(job_id: str) -> JobLinks:
    base = f"/v1/jobs/{job_id}"
    return JobLinks(self=base, events=f"{base}/events", energy=f"{base}/energy", result_glb=f"{base}/result.glb",
                    result_obj=f"{base}/result.obj", result_ply=f"{base}/result.ply",
                    highlights=f"{base}/highlights", snapshots=f"{base}/snapshots", contacts=f"{base}/contacts",
                    inputs={name: f"{base}/inputs/{name}.glb" for name in MESH_FIELDS})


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


def job_status(record: JobRecord, rq_job: Job | None, storage: Storage, cancel_requested: bool = False) -> JobStatus:
    """The JobStatus of one job (reads Redis via rq_job and, once finished, the report in storage)."""
    status, error, progress, energies, position = record.status, record.error, None, None, None
    if status not in TERMINAL:
        if rq_job is None:
            status, error = "failed", LOST
        else:
            status = _RQ_TO_STATUS.get(rq_job.get_status(refresh=False) or "", "queued")
            if status == "failed":
                error = record.error or _rq_error(rq_job)
            elif status == "queued":
                position = rq_job.get_position()
            raw = rq_job.meta.get("progress")
            if raw and status == "running":
                meta = ProgressMeta.model_validate(raw)
                progress, energies = _progress(meta), meta.energies or None
    quality, groups = None, None
    if status == "finished":
        report = storage.read_json(record.id, "report.json") or {}
        quality, groups = report.get("quality"), report.get("contact_groups")
        energies = report.get("final_energies")
        n = record.iterations or 0
        seconds = report.get("seconds", 0.0)
        progress = Progress(phase="done", iteration=n, max_iterations=iteration_cap(record) or n,
                            fraction=1.0, elapsed_s=round(seconds, 3), eta_s=0.0)
    return JobStatus(id=record.id, status=status, created_at=record.created_at, started_at=record.started_at,
                     finished_at=record.finished_at, example=record.example, attempts=record.attempts,
                     worker=record.worker, queue_position=position, progress=progress, energies=energies, error=error,
                     cancel_requested=cancel_requested and status not in TERMINAL,
                     iterations=record.iterations, converged=record.converged, quality=quality,
                     options=record.options, links=job_links(record.id), from_job=record.from_job,
                     contact_groups=groups)


def _fetch(redis, job_id: str) -> Job | None:
    try:
        return Job.fetch(job_id, connection=redis)
    except NoSuchJobError:
        return None


def sequence_status(record: JobRecord, queue, storage: Storage, cancel_requested: bool = False) -> JobStatus:
    """The JobStatus of a sequence job: progress summed over its chunks, in frames."""
    chunks = record.sequence["chunks"]
    total = sum(c["stop"] - c["first"] for c in chunks)
    status, error, progress, energies, quality = record.status, record.error, None, None, None
    if status not in TERMINAL:
        assembly = _fetch(queue.redis, record.id)
        if assembly is None:
            status, error = "failed", "the queue has no record of this unfinished job (Redis was reset or its " \
                                      "record expired); submit it again"
        else:
            done, elapsed, phase, started = 0, 0.0, "loading", False
            for c in chunks:
                job = _fetch(queue.redis, c["rq_id"])
                state = job.get_status(refresh=False) if job is not None else None
                meta = (job.meta.get("progress") if job is not None else None) or {}
                if state == "finished":
                    done += c["stop"] - c["first"]
                else:
                    done += meta.get("frames_done", 0)
                if state in ("started", "finished"):
                    started = True
                elapsed = max(elapsed, meta.get("elapsed_s", 0.0))
                if meta.get("energies"):
                    energies = meta["energies"]
            a_state = assembly.get_status(refresh=False)
            if a_state == "started":
                phase = (assembly.meta.get("progress") or {}).get("phase", "writing")
                status = "running"
            elif started:
                phase, status = "solving", "running"
            else:
                status = _RQ_TO_STATUS.get(a_state or "", "queued")
                if status == "failed":
                    error = record.error or "failed"
            eta = elapsed / done * (total - done) if done else None
            progress = Progress(phase=phase, iteration=done, max_iterations=total,
                                fraction=round(done / total, 4) if total else 0.0, elapsed_s=round(elapsed, 3),
                                eta_s=None if eta is None else round(eta, 3), frames_done=done, frames=total)
    if status == "finished":
        report = storage.read_json(record.id, "report.json") or {}
        quality = report.get("quality")
        seconds = report.get("seconds", 0.0)
        progress = Progress(phase="done", iteration=total, max_iterations=total, fraction=1.0,
                            elapsed_s=round(seconds, 3), eta_s=0.0, frames_done=total, frames=total)
    return JobStatus(id=record.id, status=status, created_at=record.created_at, started_at=record.started_at,
                     finished_at=record.finished_at, example=record.example, attempts=record.attempts,
                     worker=record.worker, queue_position=None, progress=progress, energies=energies, error=error,
                     cancel_requested=cancel_requested and status not in TERMINAL, iterations=record.iterations,
                     converged=record.converged, quality=quality, options=record.options,
                     links=sequence_links(record.id), kind="sequence", frames=record.sequence["frames"],
                     fps=record.sequence["fps"])


def sequence_links(job_id: str):
    links = job_links(job_id)
    base = f"/v1/jobs/{job_id}"
    return links.model_copy(update={"result_obj": None, "result_ply": None, "result_npz": f"{base}/result.npz",
                                    "result_zip": f"{base}/result.zip", "contacts": None})
