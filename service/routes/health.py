"""Probes: /healthz (the process answers) and /readyz (Redis and the job store answer, and a worker is alive).

Both are open even when API keys are set: they reveal nothing about jobs.
"""
from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse
from redis.exceptions import RedisError
from starlette.concurrency import run_in_threadpool

from service import deps
from service.jobs import Jobs
from service.schemas import Health, Readiness

router = APIRouter(tags=["health"])

NO_WORKER = "no worker is alive on the queue"


@router.get("/healthz", response_model=Health, summary="The API process is up")
def healthz() -> Health:
    return Health()


@router.get("/readyz", response_model=Readiness,
            summary="Redis and the job store are reachable and at least one worker is alive",
            responses={503: {"model": Readiness, "description": "Not ready"}})
async def readyz(jobs: Jobs = Depends(deps.jobs)):
    result = await run_in_threadpool(readiness, jobs)
    return JSONResponse(result.model_dump(), status_code=200 if result.ready else 503)


def readiness(jobs: Jobs) -> Readiness:
    """Each check, every failing one's reason kept (an outage of Redis and of the store at once says both): the
    store's (Storage.check, bounded to about 2 s and cached a second), Redis', then the workers' heartbeats,
    which live in Redis."""
    store = jobs.storage.check()
    try:
        jobs.queue.redis.ping()
    except RedisError as exc:
        return _readiness(redis=False, store=store, workers=0, redis_reason=f"Redis unreachable ({exc})")
    return _readiness(redis=True, store=store, workers=jobs.queue.alive_workers())


def _readiness(redis: bool, store: str | None, workers: int, redis_reason: str | None = None) -> Readiness:
    reasons = [r for r in (redis_reason, store, None if workers or not redis else NO_WORKER) if r]
    return Readiness(ready=not reasons, redis=redis, storage=store is None, workers=workers,
                     reason="; ".join(reasons) or None)
