"""/v1/jobs/{id}/energy, /v1/jobs/{id}/report.json and /v1/jobs/{id}/result.{glb,obj,ply,npz,zip,usdc}."""
import json
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse, PlainTextResponse, Response

from service import deps
from service.auth import caller
from service.errors import error_responses
from service.jobs import Jobs
from service.schemas import EnergyCurves, QualityReport

router = APIRouter(prefix="/v1/jobs", tags=["results"])

MEDIA_TYPES = {"glb": "model/gltf-binary", "obj": "model/obj", "ply": "application/octet-stream",
               "npz": "application/octet-stream", "zip": "application/zip",
               "usdc": "application/octet-stream"}  # USD crate: no registered media type


def stored_response(stored: Path | bytes, media_type: str, filename: str) -> Response:
    """A download of a stored file (Storage.file): sent from disk when it is a local path, else its bytes
    (an object store's), with the same headers."""
    if isinstance(stored, Path):
        return FileResponse(stored, media_type=media_type, filename=filename)
    return Response(stored, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/{job_id}/energy", response_model=EnergyCurves, summary="Energy per term per iteration",
            description="JSON, or CSV (one row per iteration) with `Accept: text/csv` or `?format=csv`. "
                        "Partial while the job runs.",
            responses={200: {"content": {"text/csv": {}}}, **error_responses(401, 404, 409)})
def energy(job_id: str, request: Request, format: Literal["json", "csv"] | None = None,
           owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)):
    curves = jobs.energy(job_id, owner)
    if format == "csv" or (format is None and "text/csv" in request.headers.get("accept", "")):
        return PlainTextResponse(jobs.energy_csv(curves), media_type="text/csv")
    return curves


@router.get("/{job_id}/report.json", response_model=QualityReport, summary="The quality report of a finished job",
            description="report.json as the worker wrote it: the quality measures (as the status's `quality`), "
                        "the options, timings and, by kind, the contact groups or the per-frame reports. "
                        "Downloaded as `<example or uploaded target's name>-<id>-report.json`. `409` before the "
                        "job has finished.",
            responses=error_responses(401, 404, 409))
def report(job_id: str, owner: str | None = Depends(caller), jobs: Jobs = Depends(deps.jobs)) -> Response:
    # sent as stored: validated and dumped again, a long sequence's per-frame report would cost as much as its read
    body = json.dumps(jobs.report(job_id, owner), allow_nan=False)
    name = jobs.download_name(job_id, owner, "json", "report")
    return Response(body, media_type="application/json",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/{job_id}/result.{fmt}", summary="The result mesh (vertex order of the inputs kept)",
            description="One-pose jobs: glb, obj, ply, usdc. Sequence jobs: glb (on a skinned target, rig_out "
                        "auto or skeletal: the target's own file with one animation of its joints, rotation keys "
                        "on each and translation on the root, and corrective morph targets with keyed weights; "
                        "else, or with `?rig=vertex`, one mesh with the frames as morph targets and a weights "
                        "animation), at the sequence's frame rate; npz (frames, faces, fps), zip (one PLY per "
                        "frame), usdc (USD: on a skeletal result UsdSkel, the same skeleton, clip and correctives as "
                        "blend shapes; else the mesh's points time-sampled, one time code per frame), each of the "
                        "frames as delivered.",
            response_class=FileResponse,
            responses={200: {"content": {t: {} for t in MEDIA_TYPES.values()}}, **error_responses(401, 404, 409)})
def result(job_id: str, fmt: Literal["glb", "obj", "ply", "npz", "zip", "usdc"],
           rig: Literal["as_job", "vertex"] = "as_job", owner: str | None = Depends(caller),
           jobs: Jobs = Depends(deps.jobs)) -> Response:
    return stored_response(jobs.result_file(job_id, owner, fmt, rig == "vertex"), MEDIA_TYPES[fmt],
                           jobs.download_name(job_id, owner, fmt))
