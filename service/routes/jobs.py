"""/v1/jobs: submit, list, read and cancel jobs."""
from fastapi import APIRouter, Depends, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from jobstore.index import INDEX_MAX
from service import deps
from service.auth import caller
from service.errors import error_responses
from service.jobs import Jobs
from service.schemas import JobList, JobStatus, JobSubmitForm

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

# the ways of giving a job's inputs, each (its fields, the fields it may also take) and no other field: which
# files go together is solver.io.inputs.input_kind's (INPUT_KINDS), an example or a re-solve takes no file
# (tests/service/test_service_schemathesis.py holds each against input_kind)
SUBMIT_WAYS = {
    "one pose": (("source_rest", "source_pose", "target_rest", "segmentation"), ("options",)),
    "a sequence of mesh frames": (("source_rest", "source_frames", "target_rest", "segmentation"),
                                  ("options", "sequence")),
    "a skinned, animated source": (("source_animated", "target_rest"),
                                   ("segmentation", "joint_parts", "options", "sequence")),
    "a bundled example": (("example",), ("options", "sequence")),
    "a re-solve of a finished job": (("from_job",), ("options",)),
}


def _way(title: str, required: tuple[str, ...], optional: tuple[str, ...]) -> dict:
    """One branch of the form's oneOf: ``required`` given, ``optional`` allowed, each a file (binary) or a
    non-empty text (an empty one counts as not given), any other field refused."""
    binary = {"type": "string", "format": "binary"}
    kind = {name: binary if (field.json_schema_extra or {}).get("format") == "binary" else
            {"type": "string", "minLength": 1} for name, field in JobSubmitForm.model_fields.items()}
    return {"title": title, "required": list(required), "properties": {f: kind[f] for f in required + optional},
            "additionalProperties": False}


_FORM = {"requestBody": {"required": True, "content": {"multipart/form-data": {
    "schema": {**JobSubmitForm.model_json_schema(),
               "oneOf": [_way(title, *fields) for title, fields in SUBMIT_WAYS.items()]},
    "encoding": {"options": {"contentType": "application/json"}}}}}}


@router.post("", status_code=202, response_model=JobStatus, summary="Submit a transfer",
             description="Multipart upload of `source_rest`, `source_pose` (or `source_frames`: a pose sequence), "
                         "`target_rest` and `segmentation`, or `source_animated` and `target_rest`, or "
                         "`example=<name>` (a bundled case, or a bundled sequence), or `from_job=<id>`, plus an "
                         "optional `options` JSON object (and `sequence` for a sequence). The body's `oneOf` "
                         "lists these ways: exactly one, with no field of another. Everything is validated "
                         "before the job is queued; a refusal names the field and the reason.",
             openapi_extra=_FORM, responses=error_responses(400, 401, 404, 408, 409, 413, 415, 422, 429, 503))
async def submit(request: Request, response: Response, owner: str | None = Depends(caller),
                 jobs: Jobs = Depends(deps.jobs)) -> JobStatus:
    status = await jobs.submit(request, owner)
    response.headers["Location"] = status.links.self
    return status


@router.get("", response_model=JobList, summary="Recent jobs, newest first", responses=error_responses(401))
def recent(limit: int = Query(20, ge=1, description="Page size; at most jobs_page_max (default 100) are given."),
           offset: int = Query(0, ge=0, le=INDEX_MAX, description="Jobs to skip, newest first."),
           owner: str | None = Depends(caller),
           jobs: Jobs = Depends(deps.jobs)) -> JobList:
    return jobs.recent(owner, min(limit, jobs.settings.jobs_page_max), offset)


@router.get("/{job_id}", response_model=JobStatus, summary="Status, progress, energies and quality of a job",
            responses=error_responses(401, 404, 503))
async def status(job_id: str, owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> Response:
    # serialized here: returned as a model, FastAPI would dump it, validate the dump and dump it again
    status = await jobs.status_async(job_id, owner)
    return Response(status.model_dump_json(), media_type="application/json")


@router.delete("/{job_id}", response_model=JobStatus, status_code=202,
               summary="Cancel a queued or running job, or remove a finished one (purge=true)",
               description="A queued job is cancelled at once (200); a running one is asked to stop and does "
                           "within a few iterations (202, `cancel_requested`); cancelling again answers 200. "
                           "With `purge=true` a finished, failed or cancelled job is removed with all its files "
                           "(204; afterwards 404), a live one answers 409.",
               responses={200: {"model": JobStatus, "description": "Cancelled"},
                          204: {"description": "Removed (purge=true)"}, **error_responses(401, 404, 409)})
async def cancel(job_id: str, response: Response, purge: bool = Query(False), owner: str | None = Depends(caller),
                 jobs: Jobs = Depends(deps.jobs)) -> JobStatus | Response:
    if purge:
        await run_in_threadpool(jobs.purge, job_id, owner)
        return Response(status_code=204)
    status = await run_in_threadpool(jobs.cancel, job_id, owner)
    response.status_code = 200 if status.status == "cancelled" else 202
    return status
