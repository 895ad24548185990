"""Size limits of the inputs the readers accept, checked against what a file *declares* before anything is
allocated (vertex and face counts of mesh headers, zip member sizes, .npy headers, glTF accessor counts).

No global state: every reader takes an ``InputLimits`` argument whose default is ``DEFAULT_LIMITS``; the
service builds its own from the settings (jobstore.settings, ``SHAPE_TRANSFER_MAX_*``), the command line uses
the defaults. A file over a limit raises ``LimitError``, an ``InputError`` that names the limit (the service
answers it with 413).
"""
import json
from dataclasses import dataclass

from solver.errors import InputError

MiB = 1024 * 1024


@dataclass(frozen=True)
class InputLimits:
    """The most a single input may hold (defaults admit production characters of ~200k vertices and
    sequences of hundreds of frames; the bundled bodies have 13,718 vertices, the sequences 36-60 frames)."""

    max_vertices: int = 300_000          # vertices of one mesh (or one frame)
    max_faces: int = 600_000             # triangles of one mesh
    max_frames: int = 600                # frames of a sequence (20 s at 30 fps)
    max_decompressed_bytes: int = 512 * MiB  # what a zip's members or an .npz's arrays expand to, in all; also
    #                                          the decoded frames (float64) and accessors with no data
    max_member_bytes: int = 64 * MiB     # one mesh file, and one member of a zip of frames

    def __post_init__(self):
        for name in ("max_vertices", "max_faces", "max_frames", "max_decompressed_bytes", "max_member_bytes"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be positive")


DEFAULT_LIMITS = InputLimits()


class LimitError(InputError):
    """Input over one of the InputLimits; ``limit`` is the field's name (``max_vertices``, ...)."""

    def __init__(self, source: str, reason: str, limit: str):
        self.limit = limit
        super().__init__(source, reason)


def check_limit(source: str, what: str, value: int, limits: InputLimits, limit: str) -> None:
    """LimitError unless ``value`` (a declared count or size, described by ``what``) is within ``limit``."""
    cap = getattr(limits, limit)
    if value > cap:
        raise LimitError(source, f"{what} {value}, over the limit of {cap} ({limit})", limit)


class _Constant(ValueError):
    pass


def _reject_constant(name):
    raise _Constant(name)


def loads_json(text, source: str, what: str = "JSON"):
    """json.loads that never raises anything but InputError: it refuses NaN/Infinity constants, nesting
    too deep for the parser (RecursionError) and integers too long to convert, naming ``source``."""
    try:
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("utf-8")
        return json.loads(text, parse_constant=_reject_constant)
    except _Constant as exc:
        raise InputError(source, f"not valid {what}: {exc} is not a JSON number (non-finite values are refused)") \
            from None
    except RecursionError:
        raise InputError(source, f"not valid {what}: nested too deeply") from None
    except UnicodeDecodeError as exc:
        raise InputError(source, f"not valid {what} ({exc})") from None
    except json.JSONDecodeError as exc:
        raise InputError(source, f"not valid {what} ({exc})") from None
    except (ValueError, TypeError, MemoryError) as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(source, f"not valid {what} ({type(exc).__name__}: {str(exc)[:200]})") from None


def renamed(exc: InputError, source: str) -> InputError:
    """``exc`` with another source (a form field instead of a file name), a LimitError kept one."""
    if isinstance(exc, LimitError):
        return LimitError(source, exc.reason, exc.limit)
    return InputError(source, exc.reason)


def check_frame_count(name: str, n_frames: int, n_vertices: int, limits: InputLimits) -> None:
    """LimitError if n_frames frames of n_vertices vertices are over max_frames, max_vertices, or decode
    (float64) to more than max_decompressed_bytes."""
    check_limit(name, "has frames:", n_frames, limits, "max_frames")
    check_limit(name, "has vertices per frame:", n_vertices, limits, "max_vertices")
    decoded = n_frames * n_vertices * 3 * 8
    if decoded > limits.max_decompressed_bytes:
        raise LimitError(name, f"{n_frames} frames of {n_vertices} vertices decode to {decoded} bytes, over the "
                               f"limit of {limits.max_decompressed_bytes} (max_decompressed_bytes)",
                         "max_decompressed_bytes")
