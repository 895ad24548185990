"""GET /v1/examples: the bundled examples (cases, or pose sequences) a job can name instead of uploading files."""
from pathlib import Path

from fastapi import APIRouter, Depends, Query
from fastapi.responses import FileResponse

from jobstore.inputs import EXAMPLE_KINDS, example_info, find_example
from jobstore.settings import Settings
from solver.errors import InputError
from service import deps
from service.auth import caller
from service.errors import ApiError, error_responses
from service.schemas import ExampleCase, ExampleList, JobKind

PREVIEW = "preview.png"  # tools/make_examples.py draws one per case

router = APIRouter(prefix="/v1", tags=["examples"], dependencies=[Depends(caller)])


def list_examples(examples_dir: Path, kind: str = "pose") -> list[ExampleCase]:
    """Every bundled example of ``kind`` (pose: the cases, sequence: the pose sequences) with its description,
    sorted by name."""
    sub, marker = EXAMPLE_KINDS[kind]
    examples = []
    for folder in sorted(p.parent for p in (Path(examples_dir) / sub).glob(f"*/{marker}")):
        if find_example(examples_dir, folder.name)[0] != kind:
            continue  # a sequence shadowed by a case of the same name cannot be submitted by name
        info = example_info(examples_dir, folder.name)
        examples.append(ExampleCase(name=folder.name, kind=kind, description=info.get("description", ""),
                                    up=info.get("up"), ground=info.get("ground"), frames=info.get("frames"),
                                    fps=info.get("fps"),
                                    preview=f"/v1/examples/{folder.name}/{PREVIEW}"
                                    if (folder / PREVIEW).exists() else None))
    return examples


@router.get("/examples", response_model=ExampleList, summary="Bundled examples")
def examples(kind: JobKind = Query("pose", description="pose: the example cases (examples/*/case.json); "
                                                       "sequence: the pose sequences (examples/sequences/*/)."),
             settings: Settings = Depends(deps.settings)) -> ExampleList:
    return ExampleList(examples=list_examples(settings.examples_dir, kind))


@router.get("/examples/{name}/preview.png", summary="An example's preview picture", response_class=FileResponse,
            responses={200: {"content": {"image/png": {}}}, **error_responses(401, 404)})
def preview(name: str, settings: Settings = Depends(deps.settings)) -> FileResponse:
    try:
        path = find_example(settings.examples_dir, name)[1] / PREVIEW
    except InputError as exc:
        raise ApiError(404, exc.reason, field="name") from None
    if not path.exists():
        raise ApiError(404, f"example '{name}' has no preview picture", field="name")
    return FileResponse(path, media_type="image/png")
