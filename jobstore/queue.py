"""RQ glue: the one place that knows how jobs are enqueued, inspected, cancelled and reaped.

Decisions (see docs/service.md, "RQ decisions"):
- the RQ job id is the service's job id, so Redis and storage agree;
- ``Retry(max=retries)`` re-runs a job whose worker died; the job function
  itself zeroes ``retries_left`` before re-raising its own errors, so only a
  lost worker is retried, never a deterministic solver error;
- cancelling sets a flag the running job polls (it stops itself cleanly
  within ``progress_interval_s``) and cancels a still-queued RQ job outright;
- an abandoned job (worker SIGKILLed) is found by StartedJobRegistry.cleanup,
  which every worker runs each maintenance pass and the API also runs (rate
  limited) when a job is read, so a job is never stuck ``running`` even with
  no worker left alive.
"""
import time
from datetime import datetime, timezone

from redis import Redis
from redis.asyncio import BlockingConnectionPool, Redis as AsyncRedis
from redis.asyncio.retry import Retry as AsyncRetry
from redis.backoff import ExponentialBackoff
from redis.retry import Retry as RedisRetry
from rq import Callback, Queue, Retry, Worker
from rq.exceptions import NoSuchJobError
from rq.job import Job
from rq.registry import StartedJobRegistry
from rq.timeouts import TimerDeathPenalty

from jobstore.settings import Settings

JOB_FUNCTION = "worker.jobs.run_transfer"
FAILURE_CALLBACK = "worker.jobs.record_abandoned"
CANCEL_KEY = "shape-transfer:cancel:{}"
# RQ's states of a job that has not started: waiting its turn, on its dependencies (a sequence's stages), or a
# retry's delay; a cancel drops such a job outright, and a reader reports it queued
WAITING_STATES = frozenset({"queued", "deferred", "scheduled"})
LOST = "the queue has no record of this unfinished job (Redis was reset or its record expired); submit it again"
# the API's client fails fast (1 s to connect, 3 tries: a 503 and /readyz within 5 s) but does retry: after a
# Redis restart the pool's first connection is dead
API_RETRY = RedisRetry(ExponentialBackoff(cap=0.2, base=0.05), retries=2)
ASYNC_CONNECTIONS = 32  # Redis connections of the API's event loop (status reads), shared by all its requests


def cancel_key(job_id: str) -> str:
    """Redis key whose existence asks the job to stop."""
    return CANCEL_KEY.format(job_id)


def cancel_queued(redis: Redis, rq_id: str) -> None:
    """Cancel RQ job ``rq_id`` if it has not started (WAITING_STATES); a running one stops on its cancel flag."""
    try:
        job = Job.fetch(rq_id, connection=redis)
    except NoSuchJobError:
        return
    if job.get_status() in WAITING_STATES:
        job.cancel()


class JobQueue:
    """The queue of one deployment, with the settings that shape its jobs."""

    def __init__(self, settings: Settings, redis: Redis | None = None):
        self.settings = settings
        self.redis = redis or Redis.from_url(settings.redis_url, socket_timeout=10, socket_connect_timeout=1,
                                                retry=API_RETRY)
        self._async_redis: AsyncRedis | None = None
        self.queue = Queue(settings.queue_name, connection=self.redis)
        self._last_reap = 0.0

    def enqueue(self, job_id: str) -> Job:
        s = self.settings
        return self.queue.enqueue(
            JOB_FUNCTION, job_id, job_id=job_id, description=f"shape transfer {job_id}",
            job_timeout=s.job_timeout_s, result_ttl=s.result_ttl_s, failure_ttl=s.failure_ttl_s,
            retry=Retry(max=s.retries) if s.retries else None, on_failure=Callback(FAILURE_CALLBACK))

    def fetch(self, job_id: str) -> Job | None:
        try:
            return Job.fetch(job_id, connection=self.redis)
        except NoSuchJobError:
            return None

    def fetch_with_cancel(self, job_id: str) -> tuple[Job | None, bool]:
        """The RQ job (None if Redis has no record of it) and whether a cancel was asked, in one round trip
        (what every status read of a live job needs)."""
        with self.redis.pipeline(transaction=False) as pipe:
            pipe.hgetall(Job.key_for(job_id))
            pipe.exists(cancel_key(job_id))
            data, cancel = pipe.execute()
        return self._restored(job_id, data), bool(cancel)

    async def fetch_with_cancel_async(self, job_id: str) -> tuple[Job | None, bool]:
        """fetch_with_cancel on the event loop (redis.asyncio): the API's status reads of running jobs take
        no threadpool hop; it fails fast and retries like the sync client (API_RETRY). The Job it gives uses
        the sync connection for anything further."""
        if self._async_redis is None:  # made on first use, in the loop that uses it
            # a blocking pool: 200 concurrent reads wait a moment for one of its connections, where the
            # default pool refuses past its size ("Too many connections", bench/load.py found it)
            self._async_redis = AsyncRedis(connection_pool=BlockingConnectionPool.from_url(
                self.settings.redis_url, max_connections=ASYNC_CONNECTIONS, timeout=10, socket_timeout=10,
                socket_connect_timeout=1), retry=AsyncRetry(ExponentialBackoff(cap=0.2, base=0.05), retries=2))
        async with self._async_redis.pipeline(transaction=False) as pipe:
            pipe.hgetall(Job.key_for(job_id))
            pipe.exists(cancel_key(job_id))
            data, cancel = await pipe.execute()
        return self._restored(job_id, data), bool(cancel)

    def _restored(self, job_id: str, data: dict) -> Job | None:
        if not data:
            return None
        job = Job(job_id, connection=self.redis)
        try:
            job.restore(data)
        except NoSuchJobError:  # a stray field only, e.g. a worker's last heartbeat written after the job was deleted
            return None
        return job

    def request_cancel(self, job_id: str) -> None:
        """Raise the cancel flag (seen by the running job) and drop the job if it is still queued."""
        self.redis.set(cancel_key(job_id), 1, ex=self.settings.job_timeout_s + 3600)
        cancel_queued(self.redis, job_id)

    def cancel_requested(self, job_id: str) -> bool:
        return bool(self.redis.exists(cancel_key(job_id)))

    def alive_workers(self) -> int:
        """Workers on this queue whose last heartbeat is recent enough to be alive: within two heartbeat
        intervals and half a second (a dead one drops out within 4.5 s by default, inside the 5 s /readyz
        promises, with room for the probe's own answer)."""
        horizon = 2 * self.settings.worker_heartbeat_interval_s + 0.5
        now = datetime.now(timezone.utc)
        alive = 0
        for worker in Worker.all(queue=self.queue):
            beat = worker.last_heartbeat
            if beat is not None and (now - beat.replace(tzinfo=timezone.utc)).total_seconds() <= horizon:
                alive += 1
        return alive

    def reap_due(self) -> bool:
        """True when reap_abandoned would look now."""
        return time.monotonic() - self._last_reap >= self.settings.worker_maintenance_interval_s

    def reap_abandoned(self) -> bool:
        """Retry or fail jobs whose worker stopped sending heartbeats (at most once per maintenance interval);
        True if it looked."""
        if not self.reap_due():
            return False
        self._last_reap = time.monotonic()
        StartedJobRegistry(queue=self.queue, death_penalty_class=TimerDeathPenalty).cleanup()
        return True
