"""The solver's progress callback for a job: bounded-rate progress writes, partial energies, cancel checks.

The solver calls it after every iteration. Redis and the file system are
touched at most every ``progress_interval_s`` (and on the last iteration), so
progress costs the solver nothing measurable and readers pay Redis reads only.
"""
import time

from rq.job import Job

from jobstore.queue import cancel_key
from jobstore.records import ProgressMeta
from jobstore.storage import Storage
from solver.fit.transfer import Progress


class JobCancelled(Exception):
    """Raised from the progress callback to stop the solver when the job's cancel flag is up."""


class ProgressReporter:
    """Callable passed as ``transfer(progress=...)`` for one RQ job."""

    def __init__(self, job: Job, storage: Storage, job_id: str, interval_s: float, attempt: int):
        self.job, self.storage, self.job_id, self.interval_s = job, storage, job_id, interval_s
        self.meta = ProgressMeta(attempt=attempt)
        self.iterations: list[int] = []
        self.curves: dict[str, list[float]] = {}
        self._last_flush = 0.0

    def phase(self, name: str, max_iterations: int | None = None) -> None:
        """Publish a phase change (loading, solving, writing) now."""
        self.meta.phase = name
        if max_iterations is not None:
            self.meta.max_iterations = max_iterations
        self.flush()

    def __call__(self, p: Progress) -> None:
        self.iterations.append(p.iteration)
        for term, value in p.energies.items():
            self.curves.setdefault(term, []).append(float(value))
        self.meta = self.meta.model_copy(update={"phase": "solving", "iteration": p.iteration,
                                                 "max_iterations": p.max_iterations, "elapsed_s": p.elapsed,
                                                 "energies": {k: float(v) for k, v in p.energies.items()}})
        if p.iteration == p.max_iterations or time.monotonic() - self._last_flush >= self.interval_s:
            self.flush()
            self.storage.write_json(self.job_id, "energy.json",
                                    {"iterations": self.iterations, "terms": self.curves, "complete": False})

    def flush(self) -> None:
        """Write the progress to job.meta and stop the solve if a cancel was requested."""
        self._last_flush = time.monotonic()
        self.job.meta["progress"] = self.meta.model_dump()
        self.job.save_meta()
        if self.job.connection.exists(cancel_key(self.job_id)):
            raise JobCancelled(self.job_id)
