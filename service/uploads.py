"""Streaming multipart/form-data reader with size caps enforced while the body arrives.

Starlette's own form parser spools file parts to disk with no total cap, so
POST /v1/jobs reads ``request.stream()`` itself through python-multipart's
streaming parser: file parts go straight to the job's staging folder chunk
by chunk, text parts stay in memory, and the request is refused with 413 the
moment one file passes ``max_upload_bytes`` (the segmentation ``max_segmentation_bytes``), a text field passes
``max_form_field_bytes`` or the body passes ``max_request_bytes`` (or at once,
when Content-Length already says so).
"""
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qsl

from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from jobstore.inputs import FILE_FIELDS
from jobstore.settings import Settings
from service.errors import ApiError

# the file fields are every kind of inputs' (solver.io.inputs.INPUT_KINDS), the text fields the options and the
# other ways of giving inputs
TEXT_FIELDS = ("options", "example", "sequence", "from_job")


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


async def _capped_body(request: Request, limit: int):
    """The body's chunks, refusing with 413 once more than ``limit`` bytes arrived (or are announced)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ApiError(413, f"request body of {declared} bytes is larger than the {limit}-byte limit")
    received = 0
    async for chunk in request.stream():
        received += len(chunk)
        if received > limit:
            raise ApiError(413, f"request body is larger than the {limit}-byte limit")
        yield chunk


async def _urlencoded_form(request: Request, settings: Settings) -> ReceivedForm:
    """A text-only submission (``example=...&options=...``), as HTML forms and ``curl -d`` send it."""
    limit = len(TEXT_FIELDS) * settings.max_form_field_bytes
    body = b"".join([chunk async for chunk in _capped_body(request, limit)])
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
        async for chunk in _capped_body(request, settings.max_request_bytes):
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
