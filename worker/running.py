"""What every job function of the worker shares: its stored job opened, and its work run under one error
handling (run_job_safely), so a cancel, a job Redis lost, a timeout and an error end every job the same way,
in the same words.

A job's own error is final: run_job_safely zeroes the RQ job's ``retries_left`` before re-raising, so RQ
retries only a job whose worker died (worker.jobs.record_abandoned). How a failure is written is the job's
policy (FailurePolicy): a one-pose job fails its record (fail_record), a part of a sequence (the fit, a chunk,
the smoothing, a finish job, the assembly) the whole sequence (fail_sequence).
"""
import logging
from typing import Callable, NamedTuple

from redis import Redis
from rq import get_current_job
from rq.job import Job
from rq.timeouts import JobTimeoutException

from jobstore.queue import LOST, cancel_queued
from jobstore.records import TERMINAL, JobRecord
from jobstore.sequences import cancel_parts
from jobstore.settings import Settings, get_settings
from jobstore.storage import Storage, utcnow
from jobstore.backends import open_storage
from worker.progress import JobCancelled, JobLost

log = logging.getLogger(__name__)

# how a job's failure is written: (storage, Redis, the job's record, the reason)
FailurePolicy = Callable[[Storage, Redis, JobRecord, str], None]


class OpenJob(NamedTuple):
    """What a job function works with: the deployment's settings and storage, its RQ job, its record."""
    settings: Settings
    storage: Storage
    job: Job
    record: JobRecord


# a job's work: its summary (RQ keeps it as the job's result), given the job opened
Work = Callable[[Settings, Storage, Job, JobRecord], dict]


def open_job(job_id: str) -> OpenJob:
    """Stored job ``job_id`` opened for the job function RQ runs now."""
    settings = get_settings()
    storage = open_storage(settings, patient=True)  # a store outage is waited out, not the job's failure
    record = storage.read_record(job_id)
    if record is None:
        raise RuntimeError(f"job {job_id} has no job.json in {storage.where} (does this worker use the API's "
                           "storage settings?)")
    return OpenJob(settings, storage, get_current_job(), record)


def started(opened: OpenJob, attempts: int) -> OpenJob:
    """``opened`` with its record running attempt ``attempts`` on this worker, as it stands after (a record
    settled meanwhile stays so: run_job_safely then runs nothing)."""
    record = opened.storage.update_record(opened.record.id, status="running", attempts=attempts,
                                          started_at=utcnow(), worker=opened.job.worker_name, error=None)
    return opened._replace(record=record)


def fail_record(storage: Storage, redis: Redis, record: JobRecord, reason: str) -> None:
    """A one-pose job's failure policy: its record failed for ``reason`` (``redis``: unused, the policies'
    shared signature)."""
    storage.update_record(record.id, status="failed", finished_at=utcnow(), error=reason)


def fail_sequence(storage: Storage, redis: Redis, record: JobRecord, reason: str) -> None:
    """A sequence's failure policy, whichever part failed: the parts not started dropped first (whoever reads
    the job failed finds them so), then the record, then the assembly (it would wait for ever)."""
    cancel_parts(redis, record)
    fail_record(storage, redis, record, reason)
    cancel_queued(redis, record.id)


def labelled(label: str, text: str) -> str:
    """``text`` said of part ``label`` of a sequence ("chunk 2"); a one-pose job's label is ""."""
    return f"{label}: {text}" if label else text


def failure_reason(exc: Exception, label: str, timeout_s: int) -> str:
    """job.json's error for job part ``label``'s own exception: a timeout names the setting that ended it."""
    if isinstance(exc, JobTimeoutException):  # "chunk 2 timed out after ...": no colon, as ever
        return f"{label} timed out after {timeout_s} s (job_timeout_s)".lstrip()
    return labelled(label, f"{type(exc).__name__}: {exc}")


def run_job_safely(opened: OpenJob, label: str, work: Work, on_failure: FailurePolicy) -> dict:
    """``work(*opened)``'s summary, unless the record is already final (cancelled while queued, failed by another
    part, or a late retry of a job already settled: nothing runs). A cancel records the job cancelled; a job
    Redis lost fails it (RQ can neither finish nor retry it); any other error fails it and is re-raised with no
    retry left (deterministic: running it again would fail again). ``label``: the part of a sequence, for the
    reason ("chunk 2", "assembly"; "" for a one-pose job)."""
    settings, storage, job, record = opened
    if record.status in TERMINAL:
        return {"status": record.status}
    try:
        return work(*opened)
    except JobCancelled:
        storage.update_record(record.id, status="cancelled", finished_at=utcnow())
        log.info("job %s %s", record.id, labelled(label, "cancelled"))
        return {"status": "cancelled"}
    except JobLost:
        on_failure(storage, job.connection, record, labelled(label, LOST))
        log.warning("job %s %s", record.id, labelled(label, "failed: Redis lost it while it ran"))
        return {"status": "failed"}
    except Exception as exc:
        job.retries_left = 0
        on_failure(storage, job.connection, record, failure_reason(exc, label, settings.job_timeout_s))
        raise
