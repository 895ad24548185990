"""RQ's forking Worker, tuned so a dead worker's job is noticed in seconds, not minutes, and so a Redis outage
neither stops the worker nor loses track of its job.

Stock RQ 3.1 pitfalls this class fixes:
- an idle worker blocks on the queue for ``worker_ttl - 15`` s (405 s by
  default) between heartbeats and maintenance passes, whatever
  ``maintenance_interval`` says: here it blocks one heartbeat interval
  (``job_monitoring_interval``, which also paces a busy worker's heartbeats);
- a running job's heartbeat outlives its worker by 60 s plus the monitoring
  interval before StartedJobRegistry.cleanup may call it abandoned: here by
  ``heartbeat_grace_s``;
- the work horse is forked into its own process group and survives a
  SIGKILLed worker, finishing (or racing a retry of) its job unobserved: here
  the kernel kills it with its parent (Linux PR_SET_PDEATHSIG);
- a busy worker whose Redis goes away raises out of its heartbeat and quits
  ("unhandled exception, quitting"), leaving its horse unobserved: here a
  failed heartbeat is logged and the horse watched on, and any exit the
  outage still causes is restarted by ``work_supervised`` once Redis answers;
- a Redis restarted without persistence forgets the worker, and RQ's
  heartbeat never registers it again (/readyz: "no worker is alive" while it
  works on): here each heartbeat re-registers a worker Redis has forgotten;
- a killed work horse (OOM) is failed or retried in RQ without a word to
  job.json: here ``record_failed_attempt`` writes it (``retrying`` or
  ``failed`` with the signal).
Short outages never reach this code: the worker's connection
(``worker_connection``) retries every command for ``worker_redis_retry_s``
(a minute; redis-py's Retry), and RQ's dequeue loop retries with its own
backoff.
"""
import ctypes
import os
import signal
import sys
import time

from redis import Redis
from redis.backoff import ExponentialBackoff
from redis.exceptions import RedisError
from redis.retry import Retry
from rq import Worker, worker_registration
from rq.exceptions import StopRequested

from worker.jobs import record_failed_attempt

PR_SET_PDEATHSIG = 1


def worker_connection(url: str, outage_s: float) -> Redis:
    """The worker's Redis client: every command retries (redis-py's Retry: 0.1 s doubling to 1 s between
    tries) for at least ``outage_s`` seconds of outage before it raises."""
    backoff = ExponentialBackoff(cap=1.0, base=0.1)
    retries, waited = 0, 0.0
    while waited < outage_s:
        retries += 1
        waited += backoff.compute(retries)
    return Redis.from_url(url, retry=Retry(backoff, retries=retries))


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

    max_connection_wait_time = 2.0  # RQ's dequeue backoff after a failed reconnect: 1 s, then 2 s (stock: up to 60)

    @property
    def dequeue_timeout(self) -> int:
        """How long an idle worker blocks on the queue: one heartbeat interval (each loop heartbeats)."""
        return max(1, min(int(self.job_monitoring_interval), int(self.maintenance_interval), self.worker_ttl - 15))

    def get_heartbeat_ttl(self, job, working_time: float = 0.0) -> int:
        interval = self.job_monitoring_interval
        if job.timeout and job.timeout > 0:
            interval = min(job.timeout - working_time, interval)
        return int(max(interval, 1)) + self.heartbeat_grace_s

    def main_work_horse(self, job, queue):
        die_with_parent()
        super().main_work_horse(job, queue)

    # -- Redis outages --------------------------------------------------------
    def heartbeat(self, timeout=None, pipeline=None):
        if pipeline is None:
            self.register_again_if_forgotten()
        super().heartbeat(timeout, pipeline)

    def register_again_if_forgotten(self) -> None:
        """Register this worker again if Redis has lost it (restarted without persistence), so /readyz and
        the registries see it at its next heartbeat."""
        if self.birth_date is None or self.connection.hexists(self.key, "birth"):
            return
        self.log.warning("Worker %s: Redis had forgotten this worker (restarted without persistence?); "
                    "registering again", self.name)
        with self.connection.pipeline() as p:
            self.last_heartbeat = self.last_heartbeat or self.birth_date
            p.hset(self.key, mapping=self.serialize())
            worker_registration.register(self, p)
            p.expire(self.key, self.worker_ttl + 60)
            p.execute()

    def maintain_heartbeats(self, job, execution):
        """RQ's heartbeats of a busy worker, which an outage must not turn into the worker quitting: the horse
        runs on (it waits for Redis itself), so a failed heartbeat is logged and the next one tried."""
        try:
            self.register_again_if_forgotten()
            super().maintain_heartbeats(job, execution)
        except RedisError as exc:
            self.log.warning("Worker %s: heartbeat of job %s failed, Redis unavailable (%s); watching the horse on",
                        self.name, job.id, exc)

    def unsubscribe(self):
        """RQ's, with a bounded wait for the pubsub thread: redis-py 8's stop() joins it for ever, and a
        thread that already saw the unsubscribe reply sleeps RQ's 60 s before it looks again (the worker took
        a minute to exit on SIGTERM). The thread is a daemon: leaving it is safe."""
        if self.pubsub_thread:
            self.log.info("Worker %s: unsubscribing from channel %s", self.name, self.pubsub_channel_name)
            self.pubsub.unsubscribe()
            self.pubsub_thread.stop(timeout=1)
            self.pubsub.close()

    # -- a killed work horse --------------------------------------------------
    def handle_work_horse_killed(self, job, retpid, ret_val, rusage):
        super().handle_work_horse_killed(job, retpid, ret_val, rusage)
        self._horse_death = horse_death(ret_val)

    def handle_job_failure(self, job, queue, started_job_registry=None, exc_string="", execution=None):
        """job.json for a horse that died (the job function records its own errors, a killed horse cannot),
        then RQ's failure handling (retry, or the failed registry): in that order, so that an API reading RQ's
        ``failed`` finds the record already written, with this reason."""
        cause, self._horse_death = getattr(self, "_horse_death", None), None
        if cause is not None:
            record_failed_attempt(job, cause, retried=bool(job.should_retry) and self._stopped_job_id != job.id)
        super().handle_job_failure(job, queue, started_job_registry, exc_string, execution)


def horse_death(status: int | None) -> str:
    """What ended a work horse, from its waitpid ``status``: the signal (SIGKILL: what the out-of-memory
    killer sends) or the exit code."""
    if status is not None and os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else f"signal {sig}"
        hint = " (the out-of-memory killer, or an operator)" if sig == signal.SIGKILL else ""
        return f"its work horse was killed by {name}{hint}"
    code = os.WEXITSTATUS(status) if status is not None and os.WIFEXITED(status) else status
    return f"its work horse exited with status {code}"


def work_supervised(worker: TransferWorker, burst: bool = False, logging_level: str = "INFO",
                    max_wait_s: float = 2.0) -> None:
    """``worker.work()`` until it is asked to stop (SIGTERM) or, in burst mode, runs out of jobs. RQ's work
    loop quits on any Redis error outside its dequeue (an outage longer than the connection's retries); then
    wait for Redis, checking every ``max_wait_s`` at most, and start the loop again under the same name."""
    while True:
        try:
            worker.work(burst=burst, logging_level=logging_level)
        except RedisError as exc:  # from RQ's teardown, which registers the death in Redis
            worker.log.warning("Worker %s: Redis unavailable (%s)", worker.name, exc)
        except StopRequested:
            return
        # RQ sets _stop_requested on a SIGTERM while busy, _shutdown_requested_date on any SIGTERM
        if burst or worker._stop_requested or worker._shutdown_requested_date is not None:
            return
        try:
            wait_for_redis(worker.connection, max_wait_s)
            worker.register_death()  # a live key would make register_birth refuse the name
        except StopRequested:  # SIGTERM while waiting (RQ's handler is still installed)
            return
        worker.log.info("Worker %s: Redis answers again; restarting the work loop", worker.name)


def wait_for_redis(connection: Redis, max_wait_s: float) -> None:
    """Return once ``connection`` answers PING, checking with a doubling wait of at most ``max_wait_s``."""
    wait = 0.1
    while True:
        try:
            if connection.ping():
                return
        except RedisError:
            pass
        time.sleep(wait)
        wait = min(2 * wait, max_wait_s)
