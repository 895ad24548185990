"""Streaming multipart/form-data reader with size caps enforced while the body arrives.

Starlette's own form parser spools file parts to disk with no total cap, so
POST /v1/jobs reads ``request.stream()`` itself through python-multipart's
streaming parser: file parts go straight to the job's staging folder chunk
by chunk, text parts stay in memory, and the request is refused with 413 the
moment one file passes ``max_upload_bytes`` (the segmentation ``max_segmentation_bytes``), a text field passes
``max_form_field_bytes`` or the body passes ``max_request_bytes`` (or at once,
when Content-Length already says so), with 408 once no byte arrived for
``upload_idle_timeout_s``.

Uploads in flight are capped (UploadGate) per client and in all, so that
clients stalling their bodies hold a bounded number of connections and staging
folders, each for at most the idle timeout; a refused upload's folder is
removed off the event loop (discard_staging). uvicorn has neither: its
``--timeout-keep-alive`` only closes idle connections between requests, and
``--limit-concurrency`` counts every connection and answers a plain-text 503
to every request past it, /healthz included.
"""
import asyncio
import math
import unicodedata
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qsl

from fastapi.security.utils import get_authorization_scheme_param
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.datastructures import Headers
from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from jobstore.inputs import FILE_FIELDS
from jobstore.settings import Settings
from jobstore.storage import Storage
from service.auth import owner_of
from service.errors import ApiError, error_response

# one thread removes the staging folders of refused uploads, off the event loop: removing one can take
# milliseconds on a busy disk (6 ms, an ext4 mounted with discard, against 0.26 ms quiet), and a pool of threads
# would only contend for the GIL with the loop (removals in one folder, incoming/, run one at a time anyway):
# behind 256 uploads timing out together, /healthz waited up to 0.9 s with the API's thread pool removing them,
# under 0.06 s with this one thread
_DISCARDS = ThreadPoolExecutor(1, thread_name_prefix="discard-staging")
# the file fields are every kind of inputs' (solver.io.inputs.INPUT_KINDS), the text fields the options and the
# other ways of giving inputs
TEXT_FIELDS = ("options", "example", "sequence", "from_job")


async def discard_staging(storage: Storage, job_id: str) -> None:
    """The staging folder of refused submission ``job_id`` removed (on _DISCARDS); shielded, so that a request
    cancelled meanwhile (a server shutting down) still has it removed."""
    await asyncio.shield(asyncio.get_running_loop().run_in_executor(_DISCARDS, storage.discard, job_id))


def printable(name: str) -> str:
    """``name`` without control and format characters (a NUL, an escape sequence, a bidi override): it is
    stored, listed and shown on the page as the user's."""
    return "".join(ch for ch in name if unicodedata.category(ch)[0] != "C")


@dataclass
class ReceivedForm:
    """What the client sent: stored file names by field, client file names, and text fields."""
    files: dict[str, str] = field(default_factory=dict)
    uploaded_names: dict[str, str] = field(default_factory=dict)
    text: dict[str, str] = field(default_factory=dict)


def stored_name(field_name: str, client_name: str) -> str:
    """File name in inputs/: the field plus the client's extension (which picks the mesh format)."""
    if field_name == "segmentation":
        return "segmentation.json"
    return field_name + Path(client_name).suffix.lower()


class _FormSink:
    """python-multipart callbacks writing one part at a time into ``inputs`` under the caps."""

    def __init__(self, inputs: Path, settings: Settings):
        self.inputs, self.settings = inputs, settings
        self.form = ReceivedForm()
        self._header_field, self._header_value, self._headers = b"", b"", {}
        self._name, self._out, self._text, self._size, self._open = None, None, None, 0, False

    def callbacks(self) -> dict:
        return {"on_part_begin": self._part_begin, "on_header_field": self._on_header_field,
                "on_header_value": self._on_header_value, "on_header_end": self._header_end,
                "on_headers_finished": self._headers_finished, "on_part_data": self._data,
                "on_part_end": self._part_end}

    def _part_begin(self):
        self._headers, self._header_field, self._header_value = {}, b"", b""
        self._open = True

    def _on_header_field(self, data, start, end):
        self._header_field += data[start:end]

    def _on_header_value(self, data, start, end):
        self._header_value += data[start:end]

    def _header_end(self):
        self._headers[self._header_field.lower()] = self._header_value
        self._header_field, self._header_value = b"", b""

    def _headers_finished(self):
        _, params = parse_options_header(self._headers.get(b"content-disposition", b""))
        name = params.get(b"name", b"").decode("utf-8", "replace")
        filename = params.get(b"filename")
        if name not in FILE_FIELDS and name not in TEXT_FIELDS:
            raise ApiError(400, f"unknown form field '{name}' (expected {', '.join(FILE_FIELDS + TEXT_FIELDS)})",
                           field=name or None)
        if name in self.form.files or name in self.form.text:
            raise ApiError(400, f"form field '{name}' given twice", field=name)
        self._name, self._size = name, 0
        if name in FILE_FIELDS:
            if filename is None:
                raise ApiError(422, "must be a file upload (a part with a filename)", field=name)
            client_name = printable(Path(filename.decode("utf-8", "replace").replace("\\", "/")).name) or name
            target = stored_name(name, client_name)
            self.form.files[name], self.form.uploaded_names[name] = target, client_name
            self._out = open(self.inputs / target, "wb")
        else:
            self._text = bytearray()

    def _data(self, data, start, end):
        self._size += end - start
        if self._out is not None:
            if self._name == "segmentation" and self._size > self.settings.max_segmentation_bytes:
                raise ApiError(413, f"segmentation is larger than the {self.settings.max_segmentation_bytes}-byte "
                                    "limit (max_segmentation_bytes)",
                               field=self._name, file=self.form.uploaded_names[self._name])
            if self._size > self.settings.max_upload_bytes:
                raise ApiError(413, f"file is larger than the {self.settings.max_upload_bytes}-byte limit per file",
                               field=self._name, file=self.form.uploaded_names[self._name])
            self._out.write(data[start:end])
        else:
            if self._size > self.settings.max_form_field_bytes:
                raise ApiError(413, f"longer than the {self.settings.max_form_field_bytes}-byte limit of a form "
                                    "field", field=self._name)
            self._text += data[start:end]

    def _part_end(self):
        if self._out is not None:
            self._out.close()
            self._out = None
        elif self._text is not None:
            try:
                self.form.text[self._name] = self._text.decode("utf-8")
            except UnicodeDecodeError:
                raise ApiError(422, "is not UTF-8 text", field=self._name) from None
            self._text = None
        self._open = False

    @property
    def incomplete(self) -> bool:
        """True when the body ended inside a part."""
        return self._open

    def close(self):
        if self._out is not None:
            self._out.close()


async def _capped_body(request: Request, limit: int, idle_s: float):
    """The body's chunks, refusing with 413 once more than ``limit`` bytes arrived (or are announced), and with
    408 once none arrived for ``idle_s`` seconds (_next_chunk)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ApiError(413, f"request body of {declared} bytes is larger than the {limit}-byte limit")
    received = 0
    chunks = request.stream()
    while (chunk := await _next_chunk(chunks, idle_s)) is not None:
        received += len(chunk)
        if received > limit:
            raise ApiError(413, f"request body is larger than the {limit}-byte limit")
        yield chunk


async def _next_chunk(chunks, idle_s: float) -> bytes | None:
    """The body's next chunk (None after its last), or 408 ``timeout`` after ``idle_s`` seconds with none: a
    stalled client would hold its connection and staging folder for ever (UploadGate closes the connection)."""
    try:
        async with asyncio.timeout(idle_s):
            return await anext(chunks)
    except StopAsyncIteration:
        return None
    except TimeoutError:
        raise ApiError(408, f"no part of the request body arrived for {idle_s:g} s (upload_idle_timeout_s)",
                       code="timeout") from None


async def _urlencoded_form(request: Request, settings: Settings) -> ReceivedForm:
    """A text-only submission (``example=...&options=...``), as HTML forms and ``curl -d`` send it."""
    limit = len(TEXT_FIELDS) * settings.max_form_field_bytes
    body = b"".join([chunk async for chunk in _capped_body(request, limit, settings.upload_idle_timeout_s)])
    form = ReceivedForm()
    for name, value in parse_qsl(body.decode("utf-8", "replace"), keep_blank_values=True):
        if name not in TEXT_FIELDS:
            raise ApiError(400, f"form field '{name}' is not a text field (files need multipart/form-data)",
                           field=name)
        form.text[name] = value
    return form


async def receive_form(request: Request, inputs: Path, settings: Settings) -> ReceivedForm:
    """Stream the body of ``request`` into the folder ``inputs`` (see module docstring)."""
    content_type, params = parse_options_header(request.headers.get("content-type", ""))
    if content_type == b"application/x-www-form-urlencoded":
        return await _urlencoded_form(request, settings)
    if content_type != b"multipart/form-data" or b"boundary" not in params:
        raise ApiError(415, "POST /v1/jobs takes multipart/form-data (or a urlencoded form with example=)")
    sink = _FormSink(inputs, settings)
    parser = MultipartParser(params[b"boundary"], sink.callbacks())
    try:
        async for chunk in _capped_body(request, settings.max_request_bytes, settings.upload_idle_timeout_s):
            parser.write(chunk)
        parser.finalize()
    except ApiError:
        raise
    except Exception as exc:  # python-multipart's MultipartParseError and friends
        raise ApiError(400, f"malformed multipart body ({exc})") from None
    finally:
        sink.close()
    if sink.incomplete:
        raise ApiError(400, "multipart body ended in the middle of a part")
    return sink.form


class UploadGate:
    """ASGI middleware: at most ``max_uploads_per_client`` uploads (POST /v1/jobs) of one client and
    ``max_uploads`` in all in flight, each from its headers to its answer. Past them the request is answered at
    once, before its body is read or a staging folder made: 429 ``too_many_uploads`` (that client's), 503
    ``busy`` (everyone's), with Retry-After (by then every stalled upload holding a slot has timed out). Any
    upload answered before its body has all arrived (refused, timed out, 401, 413) has its connection closed
    (closing_if_unread)."""

    def __init__(self, app: ASGIApp, settings: Settings):
        self.app, self.settings = app, settings
        self.held: Counter[str] = Counter()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST" or route_path(scope) != "/v1/jobs":
            return await self.app(scope, receive, send)
        receive, send = closing_if_unread(receive, send)
        client = upload_client(scope, keyed=bool(self.settings.api_keys))
        refusal = self.refusal(client)
        if refusal is not None:
            return await error_response(refusal.status, refusal.detail, refusal.headers)(scope, receive, send)
        self.held[client] += 1
        try:
            await self.app(scope, receive, send)
        finally:
            self.held[client] -= 1
            if not self.held[client]:
                del self.held[client]

    def refusal(self, client: str) -> ApiError | None:
        """Why ``client`` may not start another upload now, if it may not."""
        retry = {"Retry-After": str(math.ceil(self.settings.upload_idle_timeout_s))}
        per_client, total = self.settings.max_uploads_per_client, self.settings.max_uploads
        if self.held[client] >= per_client:
            return ApiError(429, f"this client already has {per_client} uploads in flight, the most it may have "
                                 "(max_uploads_per_client)", code="too_many_uploads", headers=retry)
        if self.held.total() >= total:
            return ApiError(503, f"the API already has {total} uploads in flight, the most it takes (max_uploads)",
                            code="busy", headers=retry)
        return None


def route_path(scope: Scope) -> str:
    """The request's path as the routes see it: behind uvicorn's --root-path, the scope's path starts with it."""
    return scope["path"].removeprefix(scope.get("root_path", ""))


def closing_if_unread(receive: Receive, send: Send) -> tuple[Receive, Send]:
    """(receive, send) of a request whose answer says ``Connection: close`` when it starts before the body has
    all arrived: the rest is never read, and uvicorn would keep a silent client's connection open for another
    --timeout-keep-alive (5 s) after the answer."""
    whole = False

    async def receiving() -> Message:
        nonlocal whole
        message = await receive()
        whole = whole or (message["type"] == "http.request" and not message.get("more_body", False))
        return message

    async def sending(message: Message) -> None:
        if message["type"] == "http.response.start" and not whole:
            message = {**message, "headers": [*message.get("headers", []), (b"connection", b"close")]}
        await send(message)
    return receiving, sending


def upload_client(scope: Scope, keyed: bool) -> str:
    """Whom an upload counts against: the API key it presents where keys are set (as its owner hash: the key
    itself is kept nowhere; an invalid one is answered 401 before any body is read), else its client address."""
    if keyed:
        headers = Headers(scope=scope)
        scheme, token = get_authorization_scheme_param(headers.get("authorization"))
        key = headers.get("x-api-key") or (token if scheme.lower() == "bearer" else None)
        if key:
            return "key " + owner_of(key)
    client = scope.get("client")
    return "address " + (client[0] if client else "")
