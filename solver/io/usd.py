"""USD out (usd-core): ``result.usdc``, one UsdGeom.Mesh with the result's points, faces and UVs if any; for a
sequence, its points time-sampled at one time code per frame, the stage at the sequence's frame rate.

The stage: Y up, metres (metersPerUnit 1, as the solver's inputs and the bundled examples), the mesh at
``/Result/Mesh``, ``primvars:st`` (per vertex) when UVs are given, the points' value at the default time the
first frame (so a reader that ignores time samples sees frame 0). Time codes 0 .. F-1,
timeCodesPerSecond = framesPerSecond = fps.
"""
import os
import tempfile
from pathlib import Path

import numpy as np



def written_stage(build) -> bytes:
    """.usdc bytes of a new stage, Y up and metres, that ``build(stage)`` fills (usd-core writes to a path: the
    layer goes to a temporary file and comes back as bytes)."""
    from pxr import Usd, UsdGeom
    fd, tmp = tempfile.mkstemp(suffix=".usdc")
    os.close(fd)
    try:
        stage = Usd.Stage.CreateNew(tmp)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        build(stage)
        stage.GetRootLayer().Save()
        del stage
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


def set_clip_time(stage, n_frames: int, fps: float) -> None:
    """Time codes 0 .. n_frames - 1 at ``fps`` (timeCodesPerSecond = framesPerSecond)."""
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(n_frames - 1)
    stage.SetTimeCodesPerSecond(float(fps))
    stage.SetFramesPerSecond(float(fps))


def usd_bytes(frames: np.ndarray, faces: np.ndarray, fps: float | None = None, uvs: np.ndarray | None = None) -> bytes:
    """A .usdc of (n, 3) vertices or (F, n, 3) frames at ``fps`` (a sequence needs one) with (m, 3) faces and
    optional (n, 2) per-vertex UVs."""
    from pxr import Gf, Usd, UsdGeom, Vt
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim == 2:
        frames = frames[None]
    if len(frames) > 1 and not fps:
        raise ValueError("a sequence needs its frame rate")
    faces = np.asarray(faces, dtype=np.int32)

    def build(stage) -> None:
        root = UsdGeom.Xform.Define(stage, "/Result")
        stage.SetDefaultPrim(root.GetPrim())
        mesh = define_mesh(stage, "/Result/Mesh", frames[0], faces, uvs)
        points, extent = mesh.GetPointsAttr(), mesh.GetExtentAttr()
        if len(frames) > 1:
            set_clip_time(stage, len(frames), fps)
            for k, V in enumerate(frames):
                points.Set(Vt.Vec3fArray.FromNumpy(V.astype(np.float32)), Usd.TimeCode(k))
                extent.Set(Vt.Vec3fArray([Gf.Vec3f(*V.min(0)), Gf.Vec3f(*V.max(0))]), Usd.TimeCode(k))
    return written_stage(build)


def define_mesh(stage, path: str, points: np.ndarray, faces: np.ndarray, uvs: np.ndarray | None = None):
    """A UsdGeom.Mesh at ``path``: triangles ``faces`` (m, 3) on ``points`` (n, 3), their extent, per-vertex
    ``uvs`` (n, 2) as ``primvars:st`` if given."""
    from pxr import Gf, Sdf, UsdGeom, Vt
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a triangle mesh, not a subdivision cage
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(faces, np.int32).reshape(-1)))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(points, np.float32)))
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*points.min(0)), Gf.Vec3f(*points.max(0))]))
    if uvs is not None:
        UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
                                                ).Set(Vt.Vec2fArray.FromNumpy(np.asarray(uvs, np.float32)))
    return mesh
