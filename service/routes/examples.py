"""GET /v1/examples: the bundled example cases a job can name instead of uploading files."""
from fastapi import APIRouter, Depends

from service import deps
from service.auth import caller
from service.inputs import list_examples
from service.schemas import ExampleList
from service.settings import Settings

router = APIRouter(prefix="/v1", tags=["examples"], dependencies=[Depends(caller)])


@router.get("/examples", response_model=ExampleList, summary="Bundled example cases")
def examples(settings: Settings = Depends(deps.settings)) -> ExampleList:
    return ExampleList(examples=list_examples(settings.examples_dir))
