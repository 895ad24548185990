"""The job list's index: one Redis sorted set per owner (members job ids, scores creation times), so that
GET /v1/jobs reads one page of ids instead of every job.json of every tenant.

The job folders stay the truth; the index is kept in step with them (added on submit, removed on purge and
by the retention sweep) and rebuilt from them whenever its marker key is missing: on the first start, and
after a Redis that lost its data (no persistence). Keys are namespaced by the queue name, like the
deployment they belong to.
"""
from redis import Redis

from jobstore.records import JobRecord
from jobstore.storage import Storage

INDEX_MAX = 2 ** 32 - 1  # the most members a Redis sorted set holds: no offset can be past it
NO_OWNER = "-"  # the owner of jobs submitted without API keys (owners are key hashes: never "-")


class JobIndex:
    """The job ids of one deployment (its Redis and queue name) by owner, newest first."""

    def __init__(self, redis: Redis, queue_name: str):
        self.redis = redis
        self.prefix = f"shape-transfer:{queue_name}:jobs"

    def key(self, owner: str | None) -> str:
        """The sorted set of ``owner``'s job ids."""
        return f"{self.prefix}:owner:{owner or NO_OWNER}"

    @property
    def marker(self) -> str:
        """Exists while the index holds every job of the storage folder (set by rebuild)."""
        return f"{self.prefix}:indexed"

    def add(self, record: JobRecord) -> None:
        self.redis.zadd(self.key(record.owner), {record.id: record.created_at.timestamp()})

    def remove(self, job_id: str, owner: str | None) -> None:
        self.redis.zrem(self.key(owner), job_id)

    def page(self, owner: str | None, offset: int, limit: int) -> tuple[list[str], int]:
        """Ids ``offset`` .. ``offset + limit - 1`` of ``owner``'s jobs, newest first (equal times: larger id
        first), and how many jobs the owner has; one round trip."""
        with self.redis.pipeline(transaction=False) as pipe:
            pipe.zrevrange(self.key(owner), offset, offset + limit - 1)
            pipe.zcard(self.key(owner))
            ids, total = pipe.execute()
        return [i.decode() for i in ids], total

    def ensure(self, storage: Storage) -> bool:
        """Rebuild the index from the job folders unless its marker says it is complete; True if it rebuilt."""
        if self.redis.exists(self.marker):
            return False
        self.rebuild(storage)
        return True

    def rebuild(self, storage: Storage) -> int:
        """Add every committed job of ``storage`` to its owner's set, then set the marker; the number of jobs.
        Adding is idempotent, so a job submitted meanwhile (added by its submit) is not disturbed."""
        count = 0
        with self.redis.pipeline(transaction=False) as pipe:
            for job_id in storage.job_ids():
                record = storage.read_record(job_id)
                if record is not None:
                    pipe.zadd(self.key(record.owner), {record.id: record.created_at.timestamp()})
                    count += 1
            pipe.set(self.marker, 1)
            pipe.execute()
        return count
