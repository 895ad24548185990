"""Run by Blender's Python (``bpy``, the .venv-blender of ``make blender``), not by pytest: import a GLB with
Blender's own glTF importer (an .fbx with its FBX importer, its defaults: the animation from frame 1) and write
what it made, and every mesh's evaluated points at one frame, to JSON.

    .venv-blender/bin/python tests/rig/blender_import.py RESULT.glb|RESULT.fbx FPS FRAME OUT.json

Points are in Blender's frame (Z up) and units, one list per mesh object in name order.
"""
import json
import os
import sys

import bpy

path, fps, frame, out = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
bpy.ops.wm.read_factory_settings(use_empty=True)
if path.lower().endswith(".fbx"):
    bpy.ops.import_scene.fbx(filepath=path)
else:
    bpy.ops.import_scene.gltf(filepath=path)
scene = bpy.context.scene
imported_fps = scene.render.fps / scene.render.fps_base  # an FBX's own (the glTF importer's: the default 24)
scene.render.fps = round(fps)
scene.frame_set(frame)
graph = bpy.context.evaluated_depsgraph_get()
armatures = [o for o in scene.objects if o.type == "ARMATURE"]
# (the importer keeps its bone shapes in a collection of their own)
meshes = sorted((o for o in scene.objects if o.type == "MESH"
                 and "glTF_not_exported" not in {c.name for c in o.users_collection}), key=lambda o: o.name)
found = {"armatures": [{"name": a.name, "bones": len(a.data.bones), "bone_names": [b.name for b in a.data.bones]}
                       for a in armatures],
         "actions": [{"name": a.name, "frame_range": list(a.frame_range),
                      "keys": sorted({len(c.keyframe_points) for c in a.fcurves})} for a in bpy.data.actions],
         "fps": imported_fps, "meshes": [], "points": []}
for m in meshes:
    evaluated = m.evaluated_get(graph)
    mesh = evaluated.to_mesh()
    world = evaluated.matrix_world
    found["points"].append([list(world @ v.co) for v in mesh.vertices])
    evaluated.to_mesh_clear()
    keys = m.data.shape_keys
    found["meshes"].append({"name": m.name, "parent": m.parent.name if m.parent else None,
                            "modifiers": [d.type for d in m.modifiers],
                            "vertex_groups": [g.name for g in m.vertex_groups],
                            "shape_keys": len(keys.key_blocks) if keys else 0})
with open(out, "w") as f:
    json.dump(found, f)
# bpy 4.2 as a module can crash in its own teardown at interpreter exit, after the work is done: leave at once
os._exit(0)
