"""GET /v1/examples: the bundled examples (cases, or pose sequences) a job can name instead of uploading files."""
from fastapi import APIRouter, Depends, Query

from service import deps
from service.auth import caller
from service.inputs import list_examples
from service.schemas import ExampleList, JobKind
from service.settings import Settings

router = APIRouter(prefix="/v1", tags=["examples"], dependencies=[Depends(caller)])


@router.get("/examples", response_model=ExampleList, summary="Bundled examples")
def examples(kind: JobKind = Query("pose", description="pose: the example cases (examples/*/case.json); "
                                                       "sequence: the pose sequences (examples/sequences/*/)."),
             settings: Settings = Depends(deps.settings)) -> ExampleList:
    return ExampleList(examples=list_examples(settings.examples_dir, kind))
