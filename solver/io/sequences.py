"""Reading and writing pose sequences: a zip of per-frame meshes, an .npz, a glTF/GLB with morph targets.

Every reader returns ``FrameSequence(frames (F, n, 3) float64, fps or None,
faces or None)`` with the vertex order of the file, and refuses a file whose
frames do not all have the same vertex count, naming the file and the frame.

- ``.zip``: one mesh per frame (OBJ, PLY, OFF, glTF, GLB), in the natural
  order of the member names (``frame_2`` before ``frame_10``); folders,
  hidden files and ``__MACOSX`` are skipped.
- ``.npz``: ``frames`` (F, n, 3), or ``first_frame`` (n, 3) plus
  ``frame_deltas`` (F-1, n, 3) (frame k = frame k-1 + delta k, the compact
  form of examples/sequences), optionally ``fps`` and ``faces``.
- ``.glb`` / ``.gltf`` (embedded buffers): a skinned character whose first
  animation moves its joints (a skeletal result), skinned at the animation's
  keyframes with its morph targets (solver.io.skinning.skinned_sequence), on
  the file's own vertices. Else the first mesh whose first
  primitive has morph targets (Blender shape keys exported to glTF). With a
  ``weights`` animation of that mesh's node, one frame per keyframe:
  base + Σ w_j target_j, and the frame rate from the keyframe times; without
  one, one frame per morph target (base + target_j). Node transforms are not
  applied (as solver.io.meshes).

The animated GLB written here is the converse: the first frame is the base
mesh, every later frame k a morph target (frame_k - frame_0, POSITION and
NORMAL), and one animation drives the node's weights with one-hot keyframes
at k / fps, LINEAR: between two keyframes the mesh blends linearly between
the two frames.
"""
import io
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from solver.errors import InputError
from solver.io.frames import FrameSequence
from solver.io.glb_buffer import GlbBuffer
from solver.io.gltf_scene import load_gltf, read_accessor
from solver.io.meshes import READ_FORMATS, mesh_bytes, read_mesh, write_bytes_atomic
from solver.io.skinning import skinned_sequence
from solver.limits import DEFAULT_LIMITS, InputLimits, LimitError, check_frame_count, check_limit
from solver.mesh import vertex_normals

SEQUENCE_FORMATS = ("zip", "npz", "glb", "gltf")
WRITE_SEQUENCE_FORMATS = ("glb", "npz", "zip", "usdc")


def sequence_format(name: str) -> str:
    ext = Path(name).suffix.lower().lstrip(".")
    if ext not in SEQUENCE_FORMATS:
        raise InputError(Path(name).name, f"unsupported sequence format '.{ext}' "
                                          f"(use one of {', '.join('.' + f for f in SEQUENCE_FORMATS)})")
    return ext


def read_sequence(path, name: str | None = None, limits: InputLimits = DEFAULT_LIMITS) -> FrameSequence:
    """Read a pose sequence from a path or raw bytes (``name`` picks the format and names the file in errors).

    ``limits``: the most frames, vertices per frame and decompressed bytes the file may declare, checked
    before anything is decoded (zip member sizes, .npy headers, glTF accessor counts): LimitError."""
    if isinstance(path, (bytes, bytearray)):
        data, name = bytes(path), name or "frames"
    else:
        name = name or Path(path).name
        if not Path(path).exists():
            raise InputError(name, "no such file")
        data = Path(path).read_bytes()
    ext = sequence_format(name)
    if not data:
        raise InputError(name, "file is empty")
    reader = {"zip": _read_zip, "npz": _read_npz, "glb": _read_gltf, "gltf": _read_gltf}[ext]
    seq = reader(data, name, limits)
    seq.frames = _checked(seq.frames, name, limits)
    return seq


def _checked(frames, name: str, limits: InputLimits = DEFAULT_LIMITS) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[2] != 3:
        raise InputError(name, f"frames must be (frames, vertices, 3), got shape {frames.shape}")
    if len(frames) == 0:
        raise InputError(name, "has no frames")
    check_frame_count(name, frames.shape[0], frames.shape[1], limits)
    bad = ~np.isfinite(frames).all(axis=(1, 2))
    if bad.any():
        raise InputError(name, f"frame {int(np.argmax(bad))} has non-finite coordinates")
    return frames.astype(np.float64)


def check_sequence_template(seq: FrameSequence, n_vertices: int, faces: np.ndarray, name: str) -> None:
    """InputError unless every frame has n_vertices vertices (and the file's faces, if any, are the template's)."""
    if seq.frames.shape[1] != n_vertices:
        raise InputError(name, f"frame 0 has {seq.frames.shape[1]} vertices, source_rest has {n_vertices}")
    if seq.faces is not None and not np.array_equal(np.asarray(seq.faces), faces):
        raise InputError(name, "its faces differ from source_rest's (the frames must share the template)")


# -- zip ------------------------------------------------------------------------------------

def _natural_key(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: str) -> bytes:
    """The member's bytes, reading no more than it declares (ZipInfo.file_size, checked against the limits
    before): a member whose data is longer than its header says is refused, never read whole."""
    try:
        with archive.open(info) as fh:
            data = fh.read(info.file_size + 1)
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError, ValueError) as exc:
        raise InputError(where, f"unreadable zip member ({type(exc).__name__}: {exc})") from None
    if len(data) != info.file_size:
        raise InputError(where, f"zip member holds more or less than the {info.file_size} bytes its header declares")
    return data


def _read_zip(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> FrameSequence:
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        infos = archive.infolist()
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as exc:
        raise InputError(name, f"not a readable zip archive ({exc})") from None
    members = []
    for info in infos:
        path = PurePosixPath(info.filename)
        if info.is_dir() or "__MACOSX" in path.parts or any(p.startswith(".") for p in path.parts):
            continue
        if path.suffix.lower().lstrip(".") in READ_FORMATS:
            members.append(info)
    if not members:
        raise InputError(name, f"contains no mesh files ({', '.join('.' + f for f in READ_FORMATS)})")
    check_limit(name, "has frames (mesh files):", len(members), limits, "max_frames")
    for info in members:
        check_limit(f"{name}: {info.filename}", "declares decompressed bytes:", info.file_size, limits,
                    "max_member_bytes")
    check_limit(name, "declares decompressed bytes in all:", sum(i.file_size for i in members), limits,
                "max_decompressed_bytes")
    members.sort(key=lambda i: _natural_key(i.filename))
    frames, faces = [], None
    for k, info in enumerate(members):
        member = info.filename
        where = f"{name}: frame {k} ({member})"
        try:
            V, F = read_mesh(_read_member(archive, info, where), PurePosixPath(member).name, limits)
        except InputError as exc:
            if isinstance(exc, LimitError):
                raise LimitError(where, exc.reason, exc.limit) from None
            raise InputError(where if not exc.source.startswith(where) else exc.source, exc.reason) from None
        if k == 0:
            check_frame_count(name, len(members), len(V), limits)
        if faces is None:
            faces = F
        elif len(V) != len(frames[0]):
            raise InputError(where, f"{len(V)} vertices, frame 0 ({members[0].filename}) has {len(frames[0])}")
        elif not np.array_equal(F, faces):
            raise InputError(where, f"its faces differ from frame 0's ({members[0].filename})")
        frames.append(V)
    return FrameSequence(np.stack(frames), None, faces)


# -- npz ------------------------------------------------------------------------------------

def _npz_headers(data: bytes, name: str, limits: InputLimits) -> dict[str, tuple[tuple, np.dtype]]:
    """{array name: (shape, dtype)} from the .npy headers of an .npz, read before any array is: member sizes
    (ZipInfo.file_size) and the declared array bytes are held to max_decompressed_bytes in all."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        infos = archive.infolist()
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as exc:
        raise InputError(name, f"not a readable .npz ({type(exc).__name__}: {exc})") from None
    check_limit(name, "declares decompressed bytes in all:", sum(i.file_size for i in infos), limits,
                "max_decompressed_bytes")
    headers, declared = {}, 0
    for info in infos:
        if not info.filename.endswith(".npy"):
            continue
        key = info.filename[:-4]
        try:
            with archive.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh, max_header_size=10000)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh, max_header_size=10000)
        except Exception as exc:  # numpy raises ValueError, SyntaxError, ... on a bad header
            raise InputError(name, f"not a readable .npz: array '{key}' ({type(exc).__name__}: {exc})") from None
        if dtype.hasobject:
            raise InputError(name, f"array '{key}' holds Python objects (refused)")
        size = int(np.prod(shape, dtype=object)) * dtype.itemsize
        declared += size
        if size > info.file_size:
            raise InputError(name, f"array '{key}' declares shape {tuple(shape)} ({size} bytes) but its member "
                                   f"holds {info.file_size} bytes")
        headers[key] = (tuple(shape), dtype)
    check_limit(name, "arrays declare bytes in all:", declared, limits, "max_decompressed_bytes")
    return headers


def _read_npz(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> FrameSequence:
    headers = _npz_headers(data, name, limits)
    if "frames" in headers:
        shape = headers["frames"][0]
        if len(shape) != 3 or shape[2] != 3:
            raise InputError(name, f"frames must be (frames, vertices, 3), got shape {shape}")
        check_frame_count(name, shape[0], shape[1], limits)
    elif {"first_frame", "frame_deltas"} <= set(headers):
        first, deltas = headers["first_frame"][0], headers["frame_deltas"][0]
        if len(first) != 2 or len(deltas) != 3 or deltas[1:] != first:
            raise InputError(name, f"frame_deltas {deltas} do not match first_frame {first}")
        check_frame_count(name, deltas[0] + 1, first[0], limits)
    if "faces" in headers and len(headers["faces"][0]) >= 1:
        check_limit(name, "has faces:", headers["faces"][0][0], limits, "max_faces")
    if "fps" in headers and int(np.prod(headers["fps"][0], dtype=object)) != 1:
        raise InputError(name, f"'fps' must be one number, got shape {headers['fps'][0]}")
    try:
        npz = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:
        raise InputError(name, f"not a readable .npz ({type(exc).__name__}: {exc})") from None
    try:
        with npz:
            keys = set(npz.files)
            if "frames" in keys:
                frames = np.asarray(npz["frames"], dtype=np.float64)
            elif {"first_frame", "frame_deltas"} <= keys:
                first = np.asarray(npz["first_frame"], dtype=np.float64)
                deltas = np.asarray(npz["frame_deltas"], dtype=np.float64)
                if first.ndim != 2 or deltas.ndim != 3 or deltas.shape[1:] != first.shape:
                    raise InputError(name, f"frame_deltas {deltas.shape} do not match first_frame {first.shape}")
                frames = np.concatenate([first[None], first[None] + np.cumsum(deltas, axis=0)])
            else:
                raise InputError(name, f"no 'frames' array (found: {', '.join(sorted(keys)) or 'nothing'})")
            fps = float(np.asarray(npz["fps"]).reshape(-1)[0]) if "fps" in keys else None
            faces = np.asarray(npz["faces"], dtype=np.int64) if "faces" in keys else None
    except InputError:
        raise
    except Exception as exc:  # truncated or corrupt member data, a dtype that does not convert
        raise InputError(name, f"not a readable .npz ({type(exc).__name__}: {str(exc)[:300]})") from None
    if fps is not None and not (np.isfinite(fps) and fps >= 0):
        raise InputError(name, f"'fps' is {fps}, not a frame rate")
    return FrameSequence(frames, fps, faces)


def encode_frame_deltas(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first_frame float32 (n, 3), frame_deltas float16 (F-1, n, 3)), each delta taken against the *decoded*
    previous frame, so rounding does not accumulate (error per frame ≤ half a float16 step of one delta)."""
    first = frames[0].astype(np.float32)
    decoded = first.astype(np.float64)
    deltas = np.empty((len(frames) - 1, *frames.shape[1:]), np.float16)
    for k in range(1, len(frames)):
        deltas[k - 1] = (frames[k] - decoded).astype(np.float16)
        decoded = decoded + deltas[k - 1].astype(np.float64)
    return first, deltas


# -- glTF -----------------------------------------------------------------------------------

def _read_gltf(data: bytes, name: str, limits: InputLimits = DEFAULT_LIMITS) -> FrameSequence:
    skinned = skinned_sequence(data, name, limits)
    if skinned is not None:
        return skinned
    gltf = load_gltf(data, name, limits)
    buffers: dict = {}
    mesh_index = next((m for m, mesh in enumerate(gltf.meshes or [])
                       if mesh.primitives and mesh.primitives[0].targets), None)
    if mesh_index is None:
        raise InputError(name, "has no mesh with morph targets (export the animation as shape keys / morph targets)")
    prim = gltf.meshes[mesh_index].primitives[0]
    if prim.mode not in (None, 4):
        raise InputError(name, f"mesh {mesh_index}: primitive mode {prim.mode} is not triangles")
    try:
        check_limit(name, "has morph targets:", len(prim.targets), limits, "max_frames")
        base = read_accessor(gltf, prim.attributes.POSITION, name, buffers)
        check_frame_count(name, len(prim.targets), len(base), limits)
        targets = []
        for j, target in enumerate(prim.targets):
            position = target.get("POSITION") if isinstance(target, dict) else getattr(target, "POSITION", None)
            if position is None:
                raise InputError(name, f"morph target {j} has no POSITION")
            delta = read_accessor(gltf, position, name, buffers)
            if len(delta) != len(base):
                raise InputError(name, f"morph target {j} has {len(delta)} vertices, the mesh has {len(base)}")
            targets.append(delta)
        faces = None
        if prim.indices is not None:
            faces = read_accessor(gltf, prim.indices, name, buffers)[:, 0].astype(np.int64).reshape(-1, 3)
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise InputError(name, f"malformed glTF accessors ({type(exc).__name__}: {exc})") from None
    targets = np.stack(targets)  # (T, n, 3)

    nodes = [i for i, node in enumerate(gltf.nodes or []) if node.mesh == mesh_index]
    sampler = None
    for anim in gltf.animations or []:
        for channel in anim.channels:
            if channel.target.path == "weights" and channel.target.node in nodes:
                sampler = anim.samplers[channel.sampler]
                break
        if sampler is not None:
            break
    if sampler is None:  # no animation: one frame per morph target
        return FrameSequence(base[None] + targets, None, faces)
    try:
        times = read_accessor(gltf, sampler.input, name, buffers)[:, 0]
        check_frame_count(name, len(times), len(base), limits)
        weights = read_accessor(gltf, sampler.output, name, buffers).reshape(-1)
    except InputError:
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise InputError(name, f"malformed glTF animation ({type(exc).__name__}: {exc})") from None
    T = len(targets)
    expected = len(times) * T * (3 if sampler.interpolation == "CUBICSPLINE" else 1)
    if len(weights) != expected:
        raise InputError(name, f"the weights animation has {len(weights)} values for {len(times)} keyframes "
                               f"of {T} morph targets")
    if sampler.interpolation == "CUBICSPLINE":
        weights = weights.reshape(len(times), 3, T)[:, 1]  # (in-tangent, value, out-tangent)
    weights = weights.reshape(len(times), T)
    frames = base[None] + np.einsum("kt,tnj->knj", weights, targets)
    fps = None
    if len(times) > 1:
        step = float(np.median(np.diff(times)))
        fps = round(1.0 / step, 3) if step > 0 else None
    return FrameSequence(frames, fps, faces)


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """solver.terms.shape.vertex_normals (libigl's, a fifth of the CPU time of summing face normals with
    np.add.at: most of an animated GLB's writing), +Y where a vertex has none (in no face, or only degenerate
    ones), so that every glTF normal is a unit vector."""
    vn = vertex_normals(V, F)
    return np.where(np.isfinite(vn).all(axis=1, keepdims=True), vn, np.array([0.0, 1.0, 0.0]))


def animated_glb(frames: np.ndarray, faces: np.ndarray, fps: float, normals: bool = True,
                 name: str = "shape-transfer", visual=None) -> bytes:
    """GLB of one mesh whose frames are morph targets, with a LINEAR one-hot weights animation at ``fps``.

    ``visual``: a trimesh visual of a mesh with ``faces`` (read_trimesh's: UVs, material, texture): the base
    is then frame 0 as mesh_bytes writes it textured (its normals trimesh's), the frames morph targets of it."""
    import pygltflib as g
    frames = np.asarray(frames, dtype=np.float32)
    n_frames = len(frames)
    faces64 = np.asarray(faces, dtype=np.int64)
    base = frames[0]
    if visual is None:
        buf = GlbBuffer()
        indices = buf.add(np.asarray(faces, dtype=np.uint32).reshape(-1), g.SCALAR, g.UNSIGNED_INT,
                          g.ELEMENT_ARRAY_BUFFER, minmax=False)
        primitive = g.Primitive(attributes=g.Attributes(POSITION=buf.add(base, g.VEC3, g.FLOAT, g.ARRAY_BUFFER,
                                                                         minmax=True)),
                                indices=indices, mode=g.TRIANGLES)
        gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="shape-transfer"), scene=0,
                       scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0, name=name)],
                       meshes=[g.Mesh(name=name, primitives=[primitive])])

        def normals_of(V):
            return _vertex_normals(V.astype(np.float64), faces64).astype(np.float32)
        if normals:
            base_normals = normals_of(base)
            primitive.attributes.NORMAL = buf.add(base_normals, g.VEC3, g.FLOAT, g.ARRAY_BUFFER)
    else:
        import trimesh
        gltf = g.GLTF2.load_from_bytes(mesh_bytes(base, faces64, "glb", visual))
        buf = GlbBuffer.extending(gltf)
        primitive = gltf.meshes[0].primitives[0]

        def normals_of(V):  # as mesh_bytes wrote the base's, so frame 0 of the morph is the base exactly
            return np.asarray(trimesh.Trimesh(V.astype(np.float64), faces64, process=False).vertex_normals,
                              np.float32)
        normals = primitive.attributes.NORMAL is not None
        if normals:
            base_normals = normals_of(base)
    targets = []
    for k in range(1, n_frames):
        target = {"POSITION": buf.add(frames[k] - base, g.VEC3, g.FLOAT, g.ARRAY_BUFFER, minmax=True)}
        if normals:
            target["NORMAL"] = buf.add(normals_of(frames[k]) - base_normals, g.VEC3, g.FLOAT, g.ARRAY_BUFFER)
        targets.append(target)
    primitive.targets = targets or None
    mesh = gltf.meshes[0]
    mesh.weights = [0.0] * len(targets) or None
    mesh.extras = {"targetNames": [f"frame_{k:04d}" for k in range(1, n_frames)]} if targets else None
    node = next(i for i, n in enumerate(gltf.nodes) if n.mesh == 0)
    animations = []
    if targets:
        times = (np.arange(n_frames, dtype=np.float32) / np.float32(fps)).astype(np.float32)
        weights = np.zeros((n_frames, len(targets)), np.float32)
        weights[np.arange(1, n_frames), np.arange(len(targets))] = 1.0
        t_in = buf.add(times, g.SCALAR, g.FLOAT, None, minmax=True)
        w_out = buf.add(weights.reshape(-1), g.SCALAR, g.FLOAT, None)
        animations.append(g.Animation(name="retargeted", samplers=[g.AnimationSampler(
            input=t_in, output=w_out, interpolation="LINEAR")], channels=[g.AnimationChannel(
                sampler=0, target=g.AnimationChannelTarget(node=node, path="weights"))]))
    gltf.animations = animations or None
    gltf.extras = {"fps": float(fps), "frames": int(n_frames)}
    buf.attach(gltf)
    return b"".join(gltf.save_to_bytes())


def visual_uvs(visual) -> np.ndarray | None:
    """(n, 2) per-vertex UVs of a trimesh visual (read_trimesh's), or None if it has none."""
    uv = getattr(visual, "uv", None)
    return None if uv is None else np.asarray(uv, np.float64)


def npz_bytes(frames: np.ndarray, faces: np.ndarray, fps: float, **extra) -> bytes:
    """Compressed .npz: frames float32 (F, n, 3), faces int32, fps, plus ``extra`` arrays."""
    buf = io.BytesIO()
    np.savez_compressed(buf, frames=np.asarray(frames, np.float32), faces=np.asarray(faces, np.int32),
                        fps=np.float64(fps), **extra)
    return buf.getvalue()


def zip_bytes(frames: np.ndarray, faces: np.ndarray, fmt: str = "ply", prefix: str = "frame") -> bytes:
    """A zip of one mesh per frame, frame_0000.<fmt> ..., in frame order."""
    buf = io.BytesIO()
    # deflate level 1: a third of the default's CPU time on PLY frames, and no bigger (60 walk frames of 13.7k
    # vertices: 0.62 s and 16.8 MB against 1.87 s and 17.2 MB), in the sequence assembly no worker shares
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        width = max(4, len(str(len(frames) - 1)))
        for k, V in enumerate(frames):
            archive.writestr(f"{prefix}_{k:0{width}d}.{fmt}", mesh_bytes(V, faces, fmt))
    return buf.getvalue()


def sequence_bytes(frames: np.ndarray, faces: np.ndarray, fps: float, fmt: str, visual=None) -> bytes:
    """The sequence encoded as an animated GLB, an .npz, a zip of PLY frames or a time-sampled .usdc. ``visual``
    (a trimesh visual of a mesh with ``faces``): the GLB keeps its UVs, material and texture, the .npz and the
    .usdc its UVs (``uv``, ``primvars:st``); the PLY frames stay geometry only."""
    uvs = visual_uvs(visual)
    if fmt == "usdc":
        from solver.io.usd import usd_bytes
        return usd_bytes(frames, faces, fps, uvs)
    if fmt == "glb":
        return animated_glb(frames, faces, fps, visual=visual)
    if fmt == "npz":
        return npz_bytes(frames, faces, fps, **({} if uvs is None else {"uv": uvs.astype(np.float32)}))
    if fmt == "zip":
        return zip_bytes(frames, faces)
    raise InputError(f"result.{fmt}", f"unsupported sequence output (use one of {', '.join(WRITE_SEQUENCE_FORMATS)})")


def write_sequence(path, frames: np.ndarray, faces: np.ndarray, fps: float, visual=None) -> None:
    """Write the sequence to ``path`` (.glb, .npz, .zip or .usdc, by its extension; ``visual`` as in
    sequence_bytes) atomically."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in WRITE_SEQUENCE_FORMATS:
        raise InputError(path.name, f"unsupported sequence output '.{fmt}' "
                                    f"(use one of {', '.join('.' + f for f in WRITE_SEQUENCE_FORMATS)})")
    write_bytes_atomic(path, sequence_bytes(frames, faces, fps, fmt, visual))


@dataclass
class SequenceCase:
    """A bundled sequence folder (examples/sequences/<name>/, see tools/make_sequences.py)."""
    name: str
    path: Path
    frames: np.ndarray          # (F, n, 3) float64
    fps: float
    faces: np.ndarray
    source_rest: np.ndarray
    target_rest: np.ndarray
    segmentation: dict
    info: dict


def load_sequence_case(path) -> SequenceCase:
    """Load examples/sequences/<name>/: sequence.npz, segmentation.json, case.json."""
    import json
    path = Path(path)
    npz_path = path / "sequence.npz"
    if not npz_path.exists():
        raise InputError(str(path), "not a sequence folder (no sequence.npz)")
    seq = read_sequence(npz_path)
    with np.load(npz_path) as data:
        source_rest = data["source_rest"].astype(np.float64)
        target_rest = data["target_rest"].astype(np.float64)
    info_path = path / "case.json"
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    return SequenceCase(name=info.get("name", path.name), path=path, frames=seq.frames, fps=seq.fps or 30.0,
                        faces=seq.faces, source_rest=source_rest, target_rest=target_rest,
                        segmentation=json.loads((path / "segmentation.json").read_text()), info=info)


def list_sequence_cases(root) -> list[Path]:
    return sorted(p.parent for p in Path(root).glob("*/sequence.npz"))
