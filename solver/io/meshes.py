"""Mesh reading and writing that keeps the vertex order exactly.

Point-to-point correspondence is the whole contract of the method, so nothing
here merges, splits or reorders vertices; a file whose loader would do so is
refused instead. One exception, for a target read with its visual
(read_trimesh, ``materials``): an OBJ whose texture coordinates are per face
corner (a vertex with two UVs along a seam) is split into one vertex per
position and UV corner, as a glTF stores it, so the seams keep both UVs; such
a target is a mesh of its own (solver.registration.target fits the template to it).
"""
import io
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from solver.errors import InputError
from solver.io.gltf_checks import check_gltf
from solver.io.skinning import character_mesh
from solver.limits import DEFAULT_LIMITS, InputLimits, check_limit

READ_FORMATS = ("obj", "ply", "off", "glb", "gltf")
WRITE_FORMATS = ("obj", "ply", "glb", "usdc")


def file_format(name: str) -> str:
    """Lower-case extension of ``name`` without the dot, checked against READ_FORMATS."""
    ext = Path(name).suffix.lower().lstrip(".")
    if ext not in READ_FORMATS:
        raise InputError(Path(name).name, f"unsupported mesh format '.{ext}' (use one of {', '.join(READ_FORMATS)})")
    return ext


def _obj_vertex_count(data: bytes) -> int:
    return _obj_count(data, b"v", (b" ",))


def _obj_count(data: bytes, keyword: bytes, seps=(b" ", b"\t")) -> int:
    """Lines of ``data`` that start with ``keyword`` and a separator, counted without splitting the file."""
    return sum(data.count(b"\n" + keyword + sep) + data.count(b"\r" + keyword + sep) + data.startswith(keyword + sep)
               for sep in seps)


_CUT = " (a file cut short?)"
_WHITESPACE = np.frombuffer(b" \t\n\r\v\f", np.uint8)


def _obj_bad_line(data: bytes) -> str | None:
    """Where an OBJ's first malformed vertex or face line is, or None: a vertex with fewer than three coordinates
    ('vertex 5 (line 6) has 1 coordinate'), a face with fewer than three corners, or naming a vertex the file does
    not have ('face 3 (line 12) names vertex 9, the file has 8 vertices'; a negative index counts back from the
    vertices read so far, as OBJ says). A file cut short ends in such a line; trimesh reads it as a column of
    coordinates, drops the face, or raises IndexError."""
    lines = [line.split() for line in data.splitlines()]
    total = sum(1 for fields in lines if fields[:1] == [b"v"])
    seen = faces = 0
    for number, fields in enumerate(lines, 1):
        if fields[:1] == [b"v"]:
            seen += 1
            if len(fields) < 4:
                return f"vertex {seen} (line {number}) has {_count(len(fields) - 1, 'coordinate')}, not 3{_CUT}"
        elif fields[:1] == [b"f"]:
            faces += 1
            if len(fields) < 4:
                return f"face {faces} (line {number}) has {_count(len(fields) - 1, 'corner')}, not 3 or more{_CUT}"
            for corner in fields[1:]:
                try:
                    index = int(corner.split(b"/")[0])
                except ValueError:
                    return f"face {faces} (line {number}): '{corner.decode(errors='replace')[:40]}' is not a vertex index"
                if index == 0 or index > total or -index > seen:
                    return f"face {faces} (line {number}) names vertex {index}, the file has {total} vertices"
    return None


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _values(data: bytes, chunk: int = 1 << 20) -> int:
    """Whitespace-separated values in ``data``, counted a MiB at a time without splitting it (a list of a million
    bytes objects would take a hundred times the file's size, a mask of all of it several times)."""
    count, after_space = 0, True
    for start in range(0, len(data), chunk):
        space = np.isin(np.frombuffer(data, np.uint8, min(chunk, len(data) - start), start), _WHITESPACE)
        count += int(np.count_nonzero(space[:-1] & ~space[1:])) + int(after_space and not space[0])
        after_space = bool(space[-1])
    return count


def _check_holds(name: str, n_vertices: int, n_faces: int, values: int, least: int) -> None:
    """InputError where a text file holds fewer ``values`` than the ``least`` its declared counts take."""
    if values < least:
        raise InputError(name, f"declares {n_vertices} vertices and {n_faces} faces, which take at least {least} "
                               f"values, but holds {values}{_CUT}")


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _check_counts(name: str, n_vertices: int, n_faces: int, limits: InputLimits) -> None:
    check_limit(name, "declares vertices:", n_vertices, limits, "max_vertices")
    check_limit(name, "declares faces:", n_faces, limits, "max_faces")


def _ply_header(data: bytes, name: str, limits: InputLimits) -> None:
    end = data.find(b"end_header", 0, 1 << 16)
    if not data.startswith(b"ply") or end < 0:
        raise InputError(name, "not a readable PLY mesh (no 'ply ... end_header' header in its first 64 KiB)")
    lines = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements, current = "ascii", [], None
    try:
        for line in lines:
            words = line.split()
            if not words:
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                current = [words[1], int(words[2]), 0, 0]  # name, count, fixed bytes, scalar properties
                if current[1] < 0:
                    raise ValueError("negative count")
                elements.append(current)
            elif words[0] == "property" and current is not None:
                if words[1] == "list":  # at least a triangle: the count and three items
                    current[2] += _PLY_SIZES.get(words[2], 1) + 3 * _PLY_SIZES.get(words[3], 1)
                    current[3] += 4
                else:
                    current[2] += _PLY_SIZES.get(words[1], 1)
                    current[3] += 1
    except (IndexError, ValueError):
        raise InputError(name, f"not a readable PLY mesh (malformed header line '{line[:80]}')") from None
    counts = {e[0]: e[1] for e in elements}
    n_vertices, n_faces = counts.get("vertex", 0), counts.get("face", 0)
    _check_counts(name, n_vertices, n_faces, limits)
    body = data[end + len(b"end_header"):]
    if not fmt.startswith("binary"):  # the least each element takes: its values (ascii) or fixed-size records
        _check_holds(name, n_vertices, n_faces, _values(body), sum(e[1] * e[3] for e in elements))
    elif sum(e[1] * e[2] for e in elements) > len(body):
        raise InputError(name, f"declares {n_vertices} vertices and {n_faces} faces, more than its {len(data)} "
                               "bytes can hold")


def _off_header(data: bytes, name: str, limits: InputLimits) -> None:
    words = []
    for line in data[:1 << 16].splitlines():
        words += line.split(b"#", 1)[0].split()
        if len(words) >= 3:
            break
    if not words or not words[0].upper().endswith(b"OFF"):
        return  # trimesh says what is wrong
    try:
        n_vertices, n_faces = int(words[1]), int(words[2])
    except (IndexError, ValueError):
        raise InputError(name, "not a readable OFF mesh (no vertex and face counts after 'OFF')") from None
    if n_vertices < 0 or n_faces < 0:
        raise InputError(name, "not a readable OFF mesh (negative counts)")
    _check_counts(name, n_vertices, n_faces, limits)
    # three coordinates a vertex, a corner count and three corners a face, after 'OFF', the counts and the edges'
    _check_holds(name, n_vertices, n_faces, _values(data) - min(len(words), 4), 3 * n_vertices + 4 * n_faces)


def check_mesh_header(data: bytes, ext: str, name: str, limits: InputLimits = DEFAULT_LIMITS) -> None:
    """The counts a mesh file declares (OBJ lines, PLY/OFF headers, glTF accessors) against ``limits`` and
    against the file's size, before it is parsed (LimitError / InputError)."""
    check_limit(name, "file size in bytes:", len(data), limits, "max_member_bytes")
    if ext == "obj":
        _check_counts(name, _obj_count(data, b"v"), _obj_count(data, b"f"), limits)
    elif ext == "ply":
        _ply_header(data, name, limits)
    elif ext == "off":
        _off_header(data, name, limits)
    else:
        check_gltf(data, name, limits)


def mesh_arrays(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """(V (n, 3) float64, F (m, 3) int64) of a trimesh mesh (read_trimesh's)."""
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


def read_mesh(path, name: str | None = None,
              limits: InputLimits = DEFAULT_LIMITS) -> tuple[np.ndarray, np.ndarray]:
    """Read the first triangle mesh of an OBJ/PLY/OFF/glTF/GLB file.

    path: a filesystem path or raw bytes; name: the file name used in messages
    and to pick the format (defaults to the path's name); limits: the most
    vertices, faces and bytes it may declare (checked before it is parsed).
    Returns V (n, 3) float64 and F (m, 3) int64, in file order.
    """
    mesh = read_trimesh(path, name, limits, materials=False)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _load(data: bytes, ext: str, materials: bool, resolver=None, maintain_order: bool = True):
    """trimesh's reading of ``data`` in file order, a glTF's materials only with ``materials``; ``resolver``: where
    an OBJ's material library and texture are found (trimesh.resolvers; None: not read)."""
    kwargs = {"skip_materials": not materials} if ext in ("glb", "gltf") else {}
    return trimesh.load(io.BytesIO(data), file_type=ext, process=False, maintain_order=maintain_order,
                        resolver=resolver, **kwargs)


def _obj_uv_seams(data: bytes) -> bool:
    """Whether an OBJ's faces give some vertex two texture coordinates (``f v/vt`` with a vertex on a seam)."""
    corners = re.findall(rb"(?m)(?<=\s)(-?\d+)/(-?\d+)", b"\n".join(
        line for line in data.splitlines() if line.lstrip().startswith(b"f ")))
    uv_of = {}
    for v, vt in corners:
        if uv_of.setdefault(v, vt) != vt:
            return True
    return False


def read_trimesh(path, name: str | None = None, limits: InputLimits = DEFAULT_LIMITS,
                 materials: bool = True) -> trimesh.Trimesh:
    """The first triangle mesh of a file as read_mesh reads it, as a trimesh.Trimesh in file order; with
    ``materials`` it keeps the file's visual (a glTF's UVs, material and texture, a PLY's colours), which a
    result written with mesh_bytes(..., visual=) carries on."""
    if isinstance(path, (bytes, bytearray)):
        data = bytes(path)
        name = name or "mesh"
    else:
        name = name or Path(path).name
        ext = file_format(name)
        if not Path(path).is_file():
            raise InputError(name, "no such file")
        size = Path(path).stat().st_size
        check_limit(name, "file size in bytes:", size, limits, "max_member_bytes")
        data = Path(path).read_bytes()
    ext = file_format(name)
    if not data:
        raise InputError(name, "file is empty")
    check_mesh_header(data, ext, name, limits)
    # a path's OBJ finds its .mtl and texture next to it
    resolver = None if isinstance(path, (bytes, bytearray)) else trimesh.resolvers.FilePathResolver(Path(path))
    try:
        # file order keeps one UV per vertex: a textured OBJ target with seams is split instead (see above)
        split = materials and ext == "obj" and _obj_uv_seams(data)
        loaded = _load(data, ext, materials, resolver, maintain_order=not split)
    except Exception as exc:  # trimesh raises many types on corrupt files
        try:  # a glTF whose material or image cannot be read (an external image) is read as geometry
            loaded = _load(data, ext, False) if materials and ext in ("glb", "gltf") else None
        except Exception:
            loaded = None
        if loaded is None:
            where = _obj_bad_line(data) if ext == "obj" and isinstance(exc, IndexError) else None
            raise InputError(name, where or f"not a readable {ext.upper()} mesh ({type(exc).__name__}: "
                                            f"{str(exc)[:300]})") from None
    meshes = [loaded]
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not meshes:
            raise InputError(name, "contains no triangle mesh")
        loaded = meshes[0]
    if ext in ("glb", "gltf"):  # the file's character, node transforms and skin applied (solver.io.gltf_scene)
        loaded = _character_trimesh(data, name, limits, meshes)
    if ext == "obj":
        _check_obj_read(data, name, loaded)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(name, "contains no triangle faces")
    check_limit(name, "has vertices:", len(loaded.vertices), limits, "max_vertices")
    check_limit(name, "has faces:", len(loaded.faces), limits, "max_faces")
    if ext == "obj" and not split:
        in_file = _obj_vertex_count(data)
        if in_file != len(loaded.vertices):
            raise InputError(name, f"{in_file} vertices in the file but {len(loaded.vertices)} after loading "
                                   "(per-corner UVs or normals split them); export without UVs/normals")
    return loaded


def _check_obj_read(data: bytes, name: str, loaded) -> None:
    """InputError naming the line where trimesh's reading of an OBJ lost something: vertices not (n, 3) or
    fewer faces than face lines (a polygon gives more), which a file cut short in its last line reads as."""
    if not isinstance(loaded, trimesh.Trimesh):
        return
    short = np.shape(loaded.vertices)[1:] != (3,) or len(loaded.faces) < _obj_count(data, b"f")
    where = _obj_bad_line(data) if short else None
    if where:
        raise InputError(name, where)


def _character_trimesh(data: bytes, name: str, limits: InputLimits, meshes: list) -> trimesh.Trimesh:
    """The character of a glTF file (solver.io.skinning.character_mesh) as a trimesh.Trimesh, with the visual of
    trimesh's reading of it where that reading holds the same primitives in the same order (several materials
    packed into one, as trimesh.util.concatenate does); geometry only otherwise."""
    V, F, primitives = character_mesh(data, name, limits)
    if len(meshes) == primitives:
        joined = meshes[0] if primitives == 1 else trimesh.util.concatenate(meshes)
        if len(joined.vertices) == len(V) and np.array_equal(np.asarray(joined.faces), F):
            joined.vertices = V
            return joined
    return trimesh.Trimesh(vertices=V, faces=F, process=False)


def write_mesh(path, V: np.ndarray, F: np.ndarray, visual=None) -> None:
    """Write (V, F) to ``path`` (.obj, .ply, .glb or .usdc; a GLB with ``visual``, see mesh_bytes) atomically:
    temp file then rename."""
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in WRITE_FORMATS:
        raise InputError(path.name, f"unsupported output format '.{ext}' (use one of {', '.join(WRITE_FORMATS)})")
    write_bytes_atomic(path, mesh_bytes(V, F, ext, visual))


def mesh_bytes(V: np.ndarray, F: np.ndarray, ext: str, visual=None) -> bytes:
    """Encode (V, F) as an OBJ, PLY, GLB or USD (solver.io.usd) file, vertex order kept. ``visual``: a trimesh
    visual of a mesh with F's faces (read_trimesh's: UVs, material, texture) that a GLB carries on, with V's own
    vertex normals (the other formats stay geometry only: an OBJ's material and texture would be files of their
    own)."""
    if ext == "usdc":
        from solver.io.usd import usd_bytes
        return usd_bytes(V, F)
    textured = visual is not None and ext == "glb"
    mesh = trimesh.Trimesh(vertices=np.asarray(V, dtype=np.float64), faces=np.asarray(F), process=False,
                           visual=visual.copy() if textured else None)
    data = mesh.export(file_type=ext, **({"include_normals": True} if textured else {}))
    return data.encode() if isinstance(data, str) else data


def new_file_mode(path: Path) -> int:
    """The permission bits ``path`` should get: its own where it exists, else what open() would give a new
    file (0o666 less the umask). mkstemp's temporary files are 0o600, which a result must not keep."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = new_file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
