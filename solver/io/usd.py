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

USD_FORMATS = ("usdc",)


def usd_bytes(frames: np.ndarray, faces: np.ndarray, fps: float | None = None, uvs: np.ndarray | None = None) -> bytes:
    """A .usdc of (n, 3) vertices or (F, n, 3) frames at ``fps`` (a sequence needs one) with (m, 3) faces and
    optional (n, 2) per-vertex UVs."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim == 2:
        frames = frames[None]
    if len(frames) > 1 and not fps:
        raise ValueError("a sequence needs its frame rate")
    faces = np.asarray(faces, dtype=np.int32)
    # usd-core writes to a path; the layer goes to a temporary file and comes back as bytes
    fd, tmp = tempfile.mkstemp(suffix=".usdc")
    os.close(fd)
    try:
        stage = Usd.Stage.CreateNew(tmp)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        root = UsdGeom.Xform.Define(stage, "/Result")
        stage.SetDefaultPrim(root.GetPrim())
        mesh = UsdGeom.Mesh.Define(stage, "/Result/Mesh")
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a triangle mesh, not a subdivision cage
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1)))
        points = mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(frames[0].astype(np.float32)))
        extent = mesh.CreateExtentAttr()
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*frames[0].min(0)), Gf.Vec3f(*frames[0].max(0))]))
        if len(frames) > 1:
            stage.SetStartTimeCode(0)
            stage.SetEndTimeCode(len(frames) - 1)
            stage.SetTimeCodesPerSecond(float(fps))
            stage.SetFramesPerSecond(float(fps))
            for k, V in enumerate(frames):
                points.Set(Vt.Vec3fArray.FromNumpy(V.astype(np.float32)), Usd.TimeCode(k))
                extent.Set(Vt.Vec3fArray([Gf.Vec3f(*V.min(0)), Gf.Vec3f(*V.max(0))]), Usd.TimeCode(k))
        if uvs is not None:
            st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                         UsdGeom.Tokens.vertex)
            st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(uvs, dtype=np.float32)))
        stage.GetRootLayer().Save()
        del stage
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)
