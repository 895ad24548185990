"""The solver's progress callback for a job: bounded-rate progress writes, partial energies, cancel checks.

The solver calls it after every iteration. Redis and the file system are
touched at most every ``progress_interval_s`` (and on the last iteration), so
progress costs the solver nothing measurable and readers pay Redis reads only.
A progress write is also where a job notices a Redis outage (the write is
skipped, the solve goes on) and a Redis that forgot it (``JobLost``); the
partial energy.json is skipped likewise while the job store is down.
"""
import logging
import time

from redis.exceptions import RedisError
from rq.job import Job

from jobstore.queue import cancel_key
from jobstore.records import ProgressMeta
from jobstore.storage import Storage, StorageUnavailable
from solver.solve.transfer import Progress


log = logging.getLogger(__name__)


class JobCancelled(Exception):
    """Raised from the progress callback to stop the solver when the job's cancel flag is up."""


class JobLost(Exception):
    """Raised from the progress callback when Redis no longer has the running job (restarted without
    persistence): RQ can neither finish nor retry it, so the job fails now, once, rather than run on unseen."""


def publish(job: Job, progress: dict, cancel_id: str) -> None:
    """Write ``progress`` to RQ job ``job``'s meta; JobCancelled if job ``cancel_id`` has its cancel flag up,
    JobLost if Redis has lost the job. With Redis unreachable (past the connection's own retries) the write is
    skipped and the solve goes on: progress is advisory, the result is what job.json commits."""
    try:
        with job.connection.pipeline(transaction=False) as p:
            p.exists(job.key)
            p.exists(cancel_key(cancel_id))
            known, cancelled = p.execute()
        if not known:
            raise JobLost(job.id)
        job.meta["progress"] = progress
        job.save_meta()
    except RedisError as exc:
        log.warning("job %s: progress not published, Redis unavailable (%s)", job.id, exc)
        return
    if cancelled:
        raise JobCancelled(cancel_id)


class ThrottledProgress:
    """A job's progress in its job.meta (publish): ``meta``, written at most every ``interval_s`` however fast the
    solver calls; each write checks the cancel flag of stored job ``job_id`` (a part's: its sequence's)."""

    def __init__(self, job: Job, job_id: str, interval_s: float, meta: dict):
        self.job, self.job_id, self.interval_s, self.meta = job, job_id, interval_s, meta
        self._last_flush = 0.0

    def record_step(self, p) -> None:
        """The solver's iteration ``p`` (a Progress, or a sequence's SequenceProgress) in ``meta``."""
        self.meta.update(iteration=p.iteration, max_iterations=p.max_iterations, elapsed_s=p.elapsed,
                         energies={k: float(v) for k, v in p.energies.items()})

    def due(self) -> bool:
        """Whether interval_s has passed since the last write."""
        return time.monotonic() - self._last_flush >= self.interval_s

    def poll(self) -> None:
        """flush() if due: also the target fit's check between its ICP steps."""
        if self.due():
            self.flush()

    def flush(self) -> None:
        """Write ``meta`` to job.meta now and stop the job if a cancel was requested (see publish)."""
        self._last_flush = time.monotonic()
        publish(self.job, dict(self.meta), self.job_id)


class ProgressReporter(ThrottledProgress):
    """The one-pose job's progress, passed as ``transfer(progress=...)``: ProgressMeta's fields, and with each
    write of an iteration the energy curves so far as a partial energy.json (the job's energy endpoint
    serves it while it runs), through ``storage``'s best effort: tried once, never waited for."""

    def __init__(self, job: Job, storage: Storage, job_id: str, interval_s: float, attempt: int):
        super().__init__(job, job_id, interval_s, ProgressMeta(attempt=attempt).model_dump())
        self.storage = storage.best_effort()
        self.iterations: list[int] = []
        self.curves: dict[str, list[float]] = {}
        self.written = 0  # iterations in the last energy.json written

    def phase(self, name: str, max_iterations: int | None = None) -> None:
        """Publish a phase change (loading, solving, writing) now."""
        self.meta["phase"] = name
        if max_iterations is not None:
            self.meta["max_iterations"] = max_iterations
        self.flush()

    def __call__(self, p: Progress) -> None:
        # the curves before the iteration: the cancel check's poll, on another thread, may write them between
        for term, value in p.energies.items():
            self.curves.setdefault(term, []).append(float(value))
        self.iterations.append(p.iteration)
        self.meta["phase"] = "solving"
        self.record_step(p)
        if p.iteration == p.max_iterations or self.due():
            self.flush()

    def flush(self) -> None:
        """The curves so far, then the progress: a reader told of an iteration (the page asks for the energies
        once it is) finds them, whichever flush told it (an iteration's, or the cancel check's poll)."""
        if len(self.iterations) > self.written:
            self.write_partial_energies()
        super().flush()

    def write_partial_energies(self) -> None:
        """energy.json with the curves so far (``complete: false``), or, while the job store is down, nothing but a
        warning: the next write replaces it, and the finished job's complete curves replace them all."""
        n = len(self.iterations)  # each curve holds at least as many (see __call__)
        try:
            self.storage.write_json(self.job_id, "energy.json", {"iterations": self.iterations[:n], "complete": False,
                                                                "terms": {k: v[:n] for k, v in self.curves.items()}})
            self.written = n
        except StorageUnavailable as exc:
            log.warning("job %s: partial energies not written, the job store is unavailable (%s)", self.job_id, exc)
