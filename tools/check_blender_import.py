"""Check that Blender's glTF importer reads a skinned, animated GLB as solver.io.skinning does.

bpy (Blender as a Python module, ~400 MB) is no dependency of the project: install it in a venv of its own
(``python3.11 -m venv /tmp/bpyvenv && /tmp/bpyvenv/bin/pip install bpy``: bpy 5.0.1 for Python 3.11), then

    python tools/check_blender_import.py --blender-python /tmp/bpyvenv/bin/python \\
        [examples/skinned/walk_thin_to_big/character.glb] [--frame 9]

It imports the file with ``bpy.ops.import_scene.gltf`` in that interpreter, prints what Blender made (meshes,
armature bones, actions, the scene's frame rate), evaluates the armature-deformed mesh at scene frame
``--frame`` and compares it with solver.io.skinning's frame at the same time (Blender's Z up turned back to
glTF's Y up): the largest distance, metres.
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# run inside Blender's interpreter: argv = [glb, frame, out.npy]; prints one JSON line
BLENDER_SCRIPT = r"""
import json, sys
import bpy
import numpy as np
glb, frame, out = sys.argv[-3], int(sys.argv[-2]), sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
skinned = [o for o in bpy.data.objects if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
scene = bpy.context.scene
scene.frame_set(frame)
mesh = skinned[0].evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
co = np.array([v.co[:] for v in mesh.vertices])
M = np.array(skinned[0].matrix_world)
np.save(out, co @ M[:3, :3].T + M[:3, 3])
print(json.dumps({"meshes": {o.name: len(o.data.vertices) for o in bpy.data.objects if o.type == "MESH"},
                  "armatures": {o.name: len(o.data.bones) for o in bpy.data.objects if o.type == "ARMATURE"},
                  "actions": {a.name: list(a.frame_range) for a in bpy.data.actions},
                  "fps": scene.render.fps / scene.render.fps_base, "skinned_mesh": skinned[0].name}))
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("glb", nargs="?", type=Path,
                        default=ROOT / "examples" / "skinned" / "walk_thin_to_big" / "character.glb")
    parser.add_argument("--blender-python", required=True, help="a Python interpreter that has bpy")
    parser.add_argument("--frame", type=int, default=9, help="the Blender scene frame to compare")
    args = parser.parse_args(argv)
    from solver.io.skinning import joint_matrices, read_skinned, skin_frames

    with tempfile.TemporaryDirectory() as tmp:
        script, out = Path(tmp) / "import.py", Path(tmp) / "frame.npy"
        script.write_text(BLENDER_SCRIPT)
        done = subprocess.run([args.blender_python, str(script), str(args.glb.resolve()), str(args.frame), str(out)],
                              capture_output=True, text=True, timeout=600, cwd=tmp)
        if done.returncode != 0:
            print(done.stdout[-2000:], done.stderr[-2000:], file=sys.stderr)
            return 1
        info = json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][-1])
        blender = np.load(out)
    blender = np.stack([blender[:, 0], blender[:, 2], -blender[:, 1]], axis=1)  # Blender Z up -> glTF Y up
    skinned = read_skinned(args.glb.read_bytes(), args.glb.name)
    ours = skin_frames(skinned, joint_matrices(skinned, np.array([args.frame / info["fps"]])))[0]
    info["max_distance_m"] = float(np.abs(ours - blender).max()) if ours.shape == blender.shape else None
    print(json.dumps(info, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
