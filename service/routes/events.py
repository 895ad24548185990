"""/v1/jobs/{id}/events: Server-Sent Events with progress and energies, ending with the final status.

Events: ``status`` (a JobStatus, whenever the status changes), ``progress``
(a Progress plus ``energies``, whenever the iteration changes) and, last,
``done`` (the terminal JobStatus), or ``error`` (an ErrorDetail: Redis went
away, ``not_ready``) when the stream cannot go on; the job may still be
running: read its status again, or follow it again, later. The stream reads
Redis every ``events_poll_interval_s`` and sends a comment every 15 s to keep
proxies open.
"""
import asyncio
import json
import time

from fastapi import APIRouter, Depends, Request
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from jobstore.records import TERMINAL
from jobstore.storage import StorageUnavailable
from service import deps
from service.auth import caller
from service.errors import ApiError, api_error, error_responses
from service.jobs import Jobs

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

KEEPALIVE_S = 15.0


def sse(event: str, data: dict) -> str:
    """One Server-Sent Event."""
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'), default=str, allow_nan=False)}\n\n"


@router.get("/{job_id}/events", summary="Follow a job: progress and energies as they happen",
            response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}, **error_responses(401, 404)})
async def events(job_id: str, request: Request, owner: str | None = Depends(caller),
                 jobs: Jobs = Depends(deps.jobs)) -> StreamingResponse:
    jobs.record(job_id, owner)  # 404 before the stream starts
    poll = jobs.settings.events_poll_interval_s

    async def stream():
        last_status, last_step, last_sent = None, None, time.monotonic()
        while True:
            try:
                status = await run_in_threadpool(jobs.status, job_id, owner)
            except (ApiError, StorageUnavailable) as exc:  # Redis or the store unavailable (503), or purged (404)
                yield sse("error", api_error(exc).detail.model_dump())
                return
            if status.status in TERMINAL:
                yield sse("done", status.model_dump(mode="json"))
                return
            out = []
            if status.status != last_status:
                out.append(sse("status", status.model_dump(mode="json")))
                last_status = status.status
            # a new iteration, or a sequence's next finishing part (its frames all solved, it writes on)
            step = None if status.progress is None else (status.progress.iteration, status.progress.parts_done)
            if step is not None and step != last_step:
                out.append(sse("progress", {**status.progress.model_dump(), "energies": status.energies}))
                last_step = step
            if not out and time.monotonic() - last_sent > KEEPALIVE_S:
                out.append(": keepalive\n\n")
            for chunk in out:
                yield chunk
                last_sent = time.monotonic()
            if await request.is_disconnected():
                return
            await asyncio.sleep(poll)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
