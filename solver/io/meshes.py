"""Mesh reading and writing that keeps the vertex order exactly.

Point-to-point correspondence is the whole contract of the method, so nothing
here merges, splits or reorders vertices; a file whose loader would do so is
refused instead.
"""
import io
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from solver.errors import InputError

READ_FORMATS = ("obj", "ply", "off", "glb", "gltf")
WRITE_FORMATS = ("obj", "ply", "glb")


def file_format(name: str) -> str:
    """Lower-case extension of ``name`` without the dot, checked against READ_FORMATS."""
    ext = Path(name).suffix.lower().lstrip(".")
    if ext not in READ_FORMATS:
        raise InputError(Path(name).name, f"unsupported mesh format '.{ext}' (use one of {', '.join(READ_FORMATS)})")
    return ext


def _obj_vertex_count(data: bytes) -> int:
    return sum(1 for line in data.splitlines() if line.startswith(b"v "))


def read_mesh(path, name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read the first triangle mesh of an OBJ/PLY/OFF/glTF/GLB file.

    path: a filesystem path or raw bytes; name: the file name used in messages
    and to pick the format (defaults to the path's name).
    Returns V (n, 3) float64 and F (m, 3) int64, in file order.
    """
    if isinstance(path, (bytes, bytearray)):
        data = bytes(path)
        name = name or "mesh"
    else:
        name = name or Path(path).name
        data = Path(path).read_bytes()
    ext = file_format(name)
    if not data:
        raise InputError(name, "file is empty")
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=ext, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many types on corrupt files
        raise InputError(name, f"not a readable {ext.upper()} mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not meshes:
            raise InputError(name, "contains no triangle mesh")
        # glTF scenes may carry node transforms; keep the first mesh as stored.
        loaded = meshes[0]
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(name, "contains no triangle faces")
    V = np.asarray(loaded.vertices, dtype=np.float64)
    F = np.asarray(loaded.faces, dtype=np.int64)
    if ext == "obj":
        in_file = _obj_vertex_count(data)
        if in_file != len(V):
            raise InputError(name, f"{in_file} vertices in the file but {len(V)} after loading "
                                   "(per-corner UVs or normals split them); export without UVs/normals")
    return V, F


def write_mesh(path, V: np.ndarray, F: np.ndarray) -> None:
    """Write (V, F) to ``path`` (.obj, .ply or .glb) atomically: temp file then rename."""
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in WRITE_FORMATS:
        raise InputError(path.name, f"unsupported output format '.{ext}' (use one of {', '.join(WRITE_FORMATS)})")
    write_bytes_atomic(path, mesh_bytes(V, F, ext))


def mesh_bytes(V: np.ndarray, F: np.ndarray, ext: str) -> bytes:
    """Encode (V, F) as an OBJ, PLY or GLB file, vertex order kept."""
    mesh = trimesh.Trimesh(vertices=np.asarray(V, dtype=np.float64), faces=np.asarray(F), process=False)
    data = mesh.export(file_type=ext)
    return data.encode() if isinstance(data, str) else data


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
