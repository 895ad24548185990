"""What every job function of the worker shares: its stored job opened, and its work run under one error
handling (run_job_safely), so a cancel, a job Redis lost, a timeout and an error end every job the same way,
in the same words.

A job's own error is final: run_job_safely zeroes the RQ job's ``retries_left`` before re-raising, so RQ
retries only a job whose worker died (worker.jobs.record_abandoned). How a failure is written is the job's
policy (FailurePolicy): a one-pose job fails its record (fail_record), a part of a sequence (the fit, a chunk,
the smoothing, a finish job, the assembly) the whole sequence (fail_sequence).

Work that may not return for minutes (reading a big or pathological mesh, a compiled kernel) runs ``watched``:
on a thread of its own while the job's thread polls for a cancel and, for the loading (load_watched), its
time limit, so neither waits for the work to get back to a progress callback.
"""
import logging
import threading
import time
from concurrent.futures import Future, wait
from typing import Callable, NamedTuple, TypeVar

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
T = TypeVar("T")


class Overrun(Exception):
    """A job part ran past a time limit of the deployment's own (load_timeout_s); its message is the job's
    error as stored, naming the setting."""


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
    if isinstance(exc, Overrun):
        return labelled(label, str(exc))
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


def watched(work: Callable[[], T], check: Callable[[], None], interval_s: float) -> T:
    """``work()``'s value (or its exception), computed on a thread of its own while this thread calls ``check``
    every ``interval_s`` until it is done; ``check`` raising (a cancel: JobCancelled, a limit: Overrun) ends the
    wait at once. A check inside ``work`` would wait for it to get back to one: a reader parsing a huge file,
    METIS on a pathological mesh. The thread left behind ends with the work horse, which exits after every
    job (RQ's os._exit); a daemon, so that no interpreter exit waits for it either. This thread keeps the
    signals: RQ's job timeout (SIGALRM) interrupts the wait."""
    done: Future = Future()
    threading.Thread(target=_settle, args=(done, work), name="watched", daemon=True).start()
    while not wait((done,), timeout=interval_s).done:
        check()
    return done.result()


def _settle(done: Future, work: Callable[[], T]) -> None:
    """``done`` resolved with ``work()``'s value or exception (watched's thread)."""
    try:
        done.set_result(work())
    except BaseException as exc:
        done.set_exception(exc)


def load_watched(settings: Settings, load: Callable[[], T], poll: Callable[[], None]) -> T:
    """``load()`` (a job's loading: fetching, reading and validating its inputs) watched: ``poll`` (its
    progress publisher's: a cancel raises JobCancelled) every progress_interval_s, and Overrun once it has
    taken longer than load_timeout_s; the loading phase has no progress callback of its own to check them."""
    limit = settings.load_timeout_s
    deadline = time.monotonic() + limit

    def check() -> None:
        poll()
        if time.monotonic() > deadline:
            raise Overrun(f"loading took longer than {limit:g} s (load_timeout_s)")
    return watched(lambda: lasting(settings.loading_min_s, load), check, settings.progress_interval_s)


def lasting(seconds: float, load: Callable[[], T]) -> T:
    """``load()``'s value, ``load`` called again until ``seconds`` have passed since the first call: the
    loading_min_s test hook, which makes a loading slow with the loading's own work (0: called once)."""
    start = time.monotonic()
    value = load()
    while time.monotonic() - start < seconds:
        value = load()
    return value
