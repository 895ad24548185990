"""What the studio page's viewer needs of a job: its inputs as GLB, result highlights, iteration snapshots,
contact groups."""
from typing import Literal

from fastapi import APIRouter, Depends, Query
from fastapi.responses import FileResponse, Response
from starlette.concurrency import run_in_threadpool

from service import deps
from service.auth import caller
from service.errors import error_responses
from service.jobs import Jobs
from service.routes.results import stored_response
from service.schemas import ContactGroups, Highlights, SnapshotList

router = APIRouter(prefix="/v1/jobs", tags=["views"])

GLB = {200: {"content": {"model/gltf-binary": {}}}}


@router.get("/{job_id}/inputs/{name}.glb", summary="An input mesh of the job as GLB",
            description="`source_rest`, `source_pose` (one-pose jobs) or `target_rest`, uploaded or of the job's "
                        "example, converted to GLB (vertex order kept) for viewers; a sequence job's `source_frames` "
                        "as an animated GLB laid out as its result.glb (frame 0 the base, frame k morph target k-1, "
                        "a weights animation at the job's fps); a bundled case's `target_pose_naive` (its naive "
                        "transfer, to compare with the result).",
            response_class=FileResponse, responses={**GLB, **error_responses(401, 404)})
async def input_mesh(job_id: str, name: Literal["source_rest", "source_pose", "source_frames", "target_rest",
                                                "target_pose_naive"],
                     owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> Response:
    stored = await run_in_threadpool(jobs.input_glb, job_id, owner, name)
    return stored_response(stored, "model/gltf-binary", f"{job_id}-{name}.glb")


@router.get("/{job_id}/highlights", response_model=Highlights, summary="Penetrating and contact vertices of the result",
            description="Vertex index lists (the quality report's definitions) to colour the result: "
                        "penetrating and below-ground vertices, contact vertices kept and lost.",
            responses=error_responses(401, 404, 409))
def highlights(job_id: str, owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> Highlights:
    return jobs.highlights(job_id, owner)


@router.get("/{job_id}/contacts", response_model=ContactGroups, summary="The source pose's contact groups",
            description="One-pose jobs: each contact group of source_pose (id, parts, kind, held with the job's "
                        "options, vertices, centroid), as listed at submit, or measured on the result once the job "
                        "has finished (`measured`, with each group's `kept_fraction`). A group id or part pair is "
                        "what `options.contacts.drop` and `.keep` name. `?vertices=true` adds each group's "
                        "`vertex_ids`. `409` for a sequence job.",
            responses=error_responses(401, 404, 409))
def contacts(job_id: str, vertices: bool = Query(False, description="Add each group's vertex_ids."),
             owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> ContactGroups:
    return jobs.contact_groups(job_id, owner, vertices)


@router.get("/{job_id}/snapshots", response_model=SnapshotList, summary="Iterations kept as snapshots",
            description="Iterations listed in the job's `options.snapshot_iterations` (empty if none were asked).",
            responses=error_responses(401, 404, 409))
def snapshots(job_id: str, owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> SnapshotList:
    return jobs.snapshots(job_id, owner)


@router.get("/{job_id}/snapshots/{iteration}.glb", summary="The vertices at one kept iteration, as GLB",
            response_class=FileResponse, responses={**GLB, **error_responses(401, 404, 409)})
def snapshot(job_id: str, iteration: int, owner: str | None = Depends(caller),
             jobs: Jobs = Depends(deps.jobs)) -> Response:
    stored = jobs.snapshot_file(job_id, owner, iteration)
    return stored_response(stored, "model/gltf-binary", f"{job_id}-iteration-{iteration}.glb")
