"""RQ's forking Worker, tuned so a dead worker's job is noticed in seconds, not minutes.

Stock RQ 3.1 pitfalls this class fixes:
- an idle worker blocks on the queue for ``worker_ttl - 15`` s (405 s by
  default) between maintenance passes, whatever ``maintenance_interval`` says:
  here it blocks at most one maintenance interval;
- a running job's heartbeat outlives its worker by 60 s plus the monitoring
  interval before StartedJobRegistry.cleanup may call it abandoned: here by
  ``heartbeat_grace_s``;
- the work horse is forked into its own process group and survives a
  SIGKILLed worker, finishing (or racing a retry of) its job unobserved: here
  the kernel kills it with its parent (Linux PR_SET_PDEATHSIG).
"""
import ctypes
import os
import signal
import sys

from rq import Worker

PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


class TransferWorker(Worker):
    """A forking RQ worker with short maintenance, short heartbeat grace and horses tied to their worker."""

    def __init__(self, *args, heartbeat_grace_s: int = 10, **kwargs):
        super().__init__(*args, **kwargs)
        self.heartbeat_grace_s = heartbeat_grace_s

    @property
    def dequeue_timeout(self) -> int:
        return max(1, min(int(self.maintenance_interval), self.worker_ttl - 15))

    def get_heartbeat_ttl(self, job, working_time: float = 0.0) -> int:
        interval = self.job_monitoring_interval
        if job.timeout and job.timeout > 0:
            interval = min(job.timeout - working_time, interval)
        return int(max(interval, 1)) + self.heartbeat_grace_s

    def main_work_horse(self, job, queue):
        die_with_parent()
        super().main_work_horse(job, queue)
