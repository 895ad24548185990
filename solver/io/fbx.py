"""FBX in and out through Blender's own FBX importer and exporter, the ones studios trust: Blender's Python
(bpy 4.2) runs solver/io/blender_fbx.py in a subprocess, bounded in time, and the project never imports bpy.
An .fbx comes in as the GLB Blender makes of it, which the glTF readers read unchanged (skin, animation,
joint names, units); a skeletal result goes out as the GLB of it that Blender turns into FBX.

- ``fbx_to_glb(path, label, limits)``: the GLB bytes of an .fbx file.
- ``glb_to_fbx(glb, fps, source)``: the FBX bytes of a skeletal GLB whose clip runs at ``fps`` (whole).
- ``check_fbx_out(source, fps)``: before a solve, InputError where its result could not be written as FBX.

Settings (environment): ``SHAPE_TRANSFER_BLENDER_PYTHON``, the Python with bpy (default: this checkout's
``.venv-blender/bin/python``, made by ``make blender``, else this Python if the ``fbx`` extra put bpy in it);
``SHAPE_TRANSFER_BLENDER_TIMEOUT``, seconds one conversion may take (default 300).
"""
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from solver.errors import InputError
from solver.limits import DEFAULT_LIMITS, InputLimits, check_limit

SCRIPT = Path(__file__).with_name("blender_fbx.py")
CHECKOUT_PYTHON = Path(__file__).resolve().parents[2] / ".venv-blender" / "bin" / "python"
DEFAULT_TIMEOUT_S = 300.0
MARK = "blender_fbx: "  # the line blender_fbx.py gives its reason on
INSTALL = "run `make blender` (bpy 4.2 in .venv-blender) or pip install '.[fbx]'"


def blender_python(source: str) -> str:
    """The Python that has bpy: the setting's, the checkout's .venv-blender, or this one with the extra;
    InputError naming ``source`` and what to install where there is none."""
    configured = os.environ.get("SHAPE_TRANSFER_BLENDER_PYTHON")
    if configured:
        if not os.access(configured, os.X_OK):
            raise InputError(source, f"FBX needs Blender's Python: SHAPE_TRANSFER_BLENDER_PYTHON={configured} is "
                                     f"not an executable; {INSTALL}")
        return configured
    if os.access(CHECKOUT_PYTHON, os.X_OK):
        return str(CHECKOUT_PYTHON)
    if importlib.util.find_spec("bpy") is not None:
        return sys.executable
    raise InputError(source, f"FBX is read and written by Blender (bpy), which is not installed: {INSTALL}")


def timeout_s() -> float:
    return float(os.environ.get("SHAPE_TRANSFER_BLENDER_TIMEOUT", DEFAULT_TIMEOUT_S))


def blender_reason(stderr: str, returncode: int) -> str:
    """What a failed run said: blender_fbx.py's own line, else Python's last line (a crash), else its status."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    ours = [line[len(MARK):] for line in lines if line.startswith(MARK)]
    return ours[-1] if ours else lines[-1] if lines else f"exit status {returncode}"


def run_blender(source: str, *args: str) -> None:
    """blender_fbx.py ``args`` under Blender's Python, isolated (-I: neither this environment's settings nor the
    script's folder on its path); InputError naming ``source`` with Blender's reason, or the timeout."""
    python, limit = blender_python(source), timeout_s()
    try:
        done = subprocess.run([python, "-I", str(SCRIPT), *args], capture_output=True, text=True, errors="replace",
                              timeout=limit)
    except subprocess.TimeoutExpired:
        raise InputError(source, f"Blender took longer than {limit:g} s to convert it "
                                 "(SHAPE_TRANSFER_BLENDER_TIMEOUT)") from None
    if done.returncode != 0:
        raise InputError(source, f"Blender could not convert it: {blender_reason(done.stderr, done.returncode)}")


def fbx_to_glb(path: Path, label: str, limits: InputLimits = DEFAULT_LIMITS) -> bytes:
    """The GLB Blender makes of the .fbx at ``path`` (``label`` names it in errors), its size checked against
    the limit of one mesh file first; the GLB's own counts are the glTF readers' to check."""
    check_limit(label, "file size in bytes:", Path(path).stat().st_size, limits, "max_member_bytes")
    with tempfile.TemporaryDirectory(prefix="shape-transfer-fbx-") as folder:
        out = Path(folder) / "converted.glb"
        run_blender(label, "to-glb", str(Path(path).resolve()), str(out))
        return out.read_bytes()


def check_fbx_out(source: str, fps: float) -> int:
    """The whole frame rate an FBX of a clip at ``fps`` is written at, or InputError (no Blender; a rate that is
    not whole, which Blender's glTF importer does not place on frames)."""
    blender_python(source)
    if abs(fps - round(fps)) > 1e-6:
        raise InputError(source, f"an FBX clip is written at a whole frame rate, this one runs at {fps:g} fps: "
                                 "give --fps")
    return round(fps)


def glb_to_fbx(glb: bytes, fps: float, source: str) -> bytes:
    """The FBX Blender's exporter makes of the skeletal GLB ``glb`` (its clip at ``fps``, whole; ``source``
    names the result in errors): armature, skinned meshes, one take of the clip's frames, correctives as
    shape keys with their weights."""
    rate = check_fbx_out(source, fps)
    with tempfile.TemporaryDirectory(prefix="shape-transfer-fbx-") as folder:
        path, out = Path(folder) / "result.glb", Path(folder) / "result.fbx"
        path.write_bytes(glb)
        run_blender(source, "to-fbx", str(path), str(out), str(rate))
        return out.read_bytes()
