"""A glTF/GLB file's JSON and the accessors it declares, checked against its buffers and the input limits before
anything is decoded: what a crafted file could make a reader allocate is refused first."""
import struct

from solver.errors import InputError
from solver.io.glb_buffer import ACCESSOR_WIDTH
from solver.limits import DEFAULT_LIMITS, InputLimits, LimitError, loads_json

_GLTF_SIZE = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}


def gltf_json(data: bytes, name: str) -> tuple[dict, int | None]:
    """(the glTF JSON, the length of the GLB binary chunk or None) of a .glb or .gltf file, parsed without
    building anything else; InputError if it is not one."""
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise InputError(name, "not a readable GLB file (truncated header)")
        length, kind = struct.unpack_from("<I4s", data, 12)
        if kind != b"JSON" or 20 + length > len(data):
            raise InputError(name, "not a readable GLB file (its first chunk is not a complete JSON chunk)")
        doc = loads_json(data[20:20 + length], name, "glTF JSON")
        bin_length, rest = None, 20 + length
        while rest % 4:
            rest += 1
        if rest + 8 <= len(data):
            chunk_length, chunk_kind = struct.unpack_from("<I4s", data, rest)
            if chunk_kind == b"BIN\0":
                bin_length = min(chunk_length, len(data) - rest - 8)
    else:
        doc, bin_length = loads_json(data, name, "glTF JSON"), None
    if not isinstance(doc, dict):
        raise InputError(name, "not a readable glTF file (its JSON is not an object)")
    return doc, bin_length


def check_gltf(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> dict:
    """Check every accessor of a glTF/GLB file against the buffers that hold it, before any is read: its count
    (at most 3 * max(max_vertices, max_faces) values), its bufferView's length (offset + stride * count), the
    view against its buffer and the buffer against the file; accessors with no data (zeros) count against
    max_decompressed_bytes. Returns the JSON."""
    doc, bin_length = gltf_json(data, name)
    kind = "GLB" if data[:4] == b"glTF" else "glTF"
    try:
        buffers = doc.get("buffers") or []
        sizes = []
        for b, buf in enumerate(buffers):
            declared = int(buf.get("byteLength", 0))
            uri = buf.get("uri")
            if uri is None:
                available = bin_length if b == 0 and bin_length is not None else 0
            elif isinstance(uri, str) and uri.startswith("data:"):
                available = len(uri) * 3 // 4
            else:
                available = declared  # external: refused when read
            if declared < 0 or declared > available:
                raise InputError(name, f"buffer {b} declares {declared} bytes but the file holds {available}")
            sizes.append(declared)
        views = doc.get("bufferViews") or []
        for v, view in enumerate(views):
            offset, length = int(view.get("byteOffset", 0)), int(view.get("byteLength", 0))
            buffer = int(view.get("buffer", 0))
            if not 0 <= buffer < len(sizes) or offset < 0 or length < 0 or offset + length > sizes[buffer]:
                raise InputError(name, f"bufferView {v} (bytes {offset}..{offset + length}) lies outside its buffer")
        cap = 3 * max(limits.max_vertices, limits.max_faces)
        zeros = 0
        for a, acc in enumerate(doc.get("accessors") or []):
            count = int(acc.get("count", 0))
            width = ACCESSOR_WIDTH.get(acc.get("type"), 16)
            size = _GLTF_SIZE.get(acc.get("componentType"), 4)
            if count < 0:
                raise InputError(name, f"accessor {a} has a negative count")
            if count * width > cap:
                limit = "max_faces" if limits.max_faces >= limits.max_vertices else "max_vertices"
                raise LimitError(name, f"accessor {a} declares {count} {acc.get('type')} elements, over the limit "
                                       f"of {cap // width} (3 x max(max_vertices, max_faces))", limit)
            view = acc.get("bufferView")
            if view is None:
                zeros += count * width * 8
                continue
            view = int(view)
            if not 0 <= view < len(views):
                raise InputError(name, f"accessor {a} names bufferView {view}, which does not exist")
            stride = int(views[view].get("byteStride") or size * width)
            need = int(acc.get("byteOffset", 0)) + (stride * (count - 1) + size * width if count else 0)
            if need > int(views[view].get("byteLength", 0)):
                raise InputError(name, f"accessor {a} declares {count} elements ({need} bytes), more than its "
                                       f"bufferView {view} holds ({views[view].get('byteLength', 0)} bytes)")
        if zeros > limits.max_decompressed_bytes:
            raise LimitError(name, f"accessors with no buffer data expand to {zeros} bytes, over the limit of "
                                   f"{limits.max_decompressed_bytes} (max_decompressed_bytes)", "max_decompressed_bytes")
    except LimitError:
        raise
    except InputError as exc:
        raise InputError(name, f"not a readable {kind} file ({exc.reason})") from None
    except (AttributeError, TypeError, ValueError, OverflowError) as exc:
        raise InputError(name, f"not a readable {kind} file (malformed JSON: {type(exc).__name__}: {exc})") from None
    return doc
