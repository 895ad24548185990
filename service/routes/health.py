"""Probes: /healthz (the process answers) and /readyz (Redis answers and a worker is alive).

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


@router.get("/healthz", response_model=Health, summary="The API process is up")
def healthz() -> Health:
    return Health()


@router.get("/readyz", response_model=Readiness, summary="Redis is reachable and at least one worker is alive",
            responses={503: {"model": Readiness, "description": "Not ready"}})
async def readyz(jobs: Jobs = Depends(deps.jobs)):
    def check() -> Readiness:
        try:
            jobs.queue.redis.ping()
        except RedisError as exc:
            return Readiness(ready=False, redis=False, workers=0, reason=f"Redis unreachable ({exc})")
        workers = jobs.queue.alive_workers()
        return Readiness(ready=workers > 0, redis=True, workers=workers,
                         reason=None if workers else "no worker is alive on the queue")
    result = await run_in_threadpool(check)
    return JSONResponse(result.model_dump(), status_code=200 if result.ready else 503)
