"""The service's one error type and its JSON form (schemas.ErrorResponse) for every 4xx/5xx."""
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path

from solver.errors import InputError, field_error
from solver.limits import LimitError

from jobstore.storage import StorageUnavailable
from service.schemas import ErrorDetail, ErrorResponse

_CODES = {400: "bad_request", 401: "unauthorized", 404: "not_found", 405: "method_not_allowed",
          408: "timeout", 409: "conflict", 413: "too_large", 415: "unsupported_media_type", 422: "invalid_input",
          429: "too_many_uploads", 503: "not_ready"}


class ApiError(Exception):
    """An answer other than success: HTTP status plus an ErrorDetail."""

    def __init__(self, status: int, reason: str, *, code: str | None = None, field: str | None = None,
                 file: str | None = None, headers: dict | None = None):
        super().__init__(reason)
        self.status = status
        self.detail = ErrorDetail(code=code or _CODES.get(status, "error"), field=field, file=file, reason=reason)
        self.headers = headers

    @classmethod
    def from_input_error(cls, exc: InputError, uploaded_names: dict[str, str]) -> "ApiError":
        """422 naming the form field (InputError.source) and, for a file, the client's file name; 413
        (``too_large``) for input over one of the size limits (LimitError, its reason names the limit)."""
        field = exc.source
        if isinstance(exc, LimitError):
            return cls(413, exc.reason, code="too_large", field=field, file=uploaded_names.get(field))
        code = "invalid_options" if field.startswith("options") else "invalid_input"
        return cls(422, exc.reason, code=code, field=field, file=uploaded_names.get(field))


def api_error(exc: ApiError | StorageUnavailable) -> ApiError:
    """``exc`` as the ApiError it is answered with: a job store that does not answer is 503 ``not_ready``, as an
    unreachable Redis is (the request may succeed once it is back: the client tries again later)."""
    if isinstance(exc, StorageUnavailable):
        return ApiError(503, f"the job store is unavailable ({exc})")
    return exc


def error_response(status: int, detail: ErrorDetail, headers: dict | None = None) -> JSONResponse:
    return JSONResponse(ErrorResponse(detail=detail).model_dump(), status_code=status, headers=headers)


def install_error_handlers(app: FastAPI) -> None:
    """Make ApiError, Starlette's HTTP errors, FastAPI's validation errors and an outage of the job store (from
    whichever route read or wrote it: one handler, no try in each) all answer ErrorResponse."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return error_response(exc.status, exc.detail, exc.headers)

    @app.exception_handler(StorageUnavailable)
    async def _store_unavailable(request: Request, exc: StorageUnavailable):
        return await _api_error(request, api_error(exc))

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        reason = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        detail = ErrorDetail(code=_CODES.get(exc.status_code, "error"), reason=reason)
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405:
            headers = {**(headers or {}), "Allow": ", ".join(allowed_methods(request))}
        return error_response(exc.status_code, detail, headers)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        error = field_error(exc, skip=("query", "path", "body", "header"))
        detail = ErrorDetail(code="invalid_input", field=error.source or None, reason=error.reason)
        return error_response(422, detail)


def allowed_methods(request: Request) -> list[str]:
    """Every method the API documents at the request's path: Starlette's own 405 names only the first
    route that matched the path (GET of /v1/jobs/{id}, not its DELETE)."""
    methods = set()
    for template, operations in request.app.openapi()["paths"].items():
        if compile_path(template)[0].match(request.url.path):
            methods |= {method.upper() for method in operations}
    return sorted(methods)


def documented_errors(schema: dict) -> dict:
    """``schema`` (an OpenAPI document) with FastAPI's default 422 body (HTTPValidationError) replaced by
    ErrorResponse, the body every 422 really has."""
    for operations in schema["paths"].values():
        for operation in operations.values():
            body = operation.get("responses", {}).get("422", {}).get("content", {}).get("application/json", {})
            if body.get("schema", {}).get("$ref", "").endswith("/HTTPValidationError"):
                body["schema"] = {"$ref": "#/components/schemas/ErrorResponse"}
    for name in ("HTTPValidationError", "ValidationError"):
        schema.get("components", {}).get("schemas", {}).pop(name, None)
    return schema


def error_responses(*statuses: int) -> dict:
    """OpenAPI ``responses`` entries documenting ErrorResponse for these statuses."""
    return {s: {"model": ErrorResponse, "description": _CODES.get(s, "error").replace("_", " ")} for s in statuses}
