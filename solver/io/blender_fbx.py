"""Run by a Python with Blender's ``bpy`` 4.2 (``make blender``'s .venv-blender, or a venv with the ``fbx``
extra), never imported by the project: solver.io.fbx runs it in a subprocess, because bpy is a 300 MB module
with global state and a teardown that can crash, and because FBX is read and written here by the importer
and exporter studios trust, Blender's own.

    python blender_fbx.py to-glb IN.fbx OUT.glb         # an FBX character as the glTF readers read one
    python blender_fbx.py to-fbx IN.glb OUT.fbx FPS     # a skeletal GLB result as FBX

A failure ends with one line on stderr, ``blender_fbx: <reason>``, and exit status 1.
"""
import os
import sys

import bpy

MARK = "blender_fbx: "


def fail(reason) -> None:
    """The one line solver.io.fbx reports, then out at once (bpy's teardown is not needed)."""
    print(MARK + " ".join(str(reason).split()), file=sys.stderr, flush=True)
    os._exit(1)


def scene_objects(kind: str) -> list:
    return [o for o in bpy.context.scene.objects if o.type == kind]


def to_glb(source: str, out: str) -> None:
    """The FBX's armature, meshes, skin and animation as a GLB: the bones as the file orients them (no automatic
    orientation, no leaf bones dropped), the animation at the file's own times (no frame offset), then every
    action sampled on every frame on every bone (no channel optimised away: the readers take its keyframes as
    the frames), shape keys and their weights, Y up, in metres (a centimetre rig keeps its 0.01 scale node)."""
    bpy.ops.import_scene.fbx(filepath=source, automatic_bone_orientation=False, ignore_leaf_bones=False,
                             use_anim=True, anim_offset=0.0)
    if not scene_objects("MESH"):
        fail("it holds no mesh")
    # the importer keys at the rounded frame rate and keeps the rest in fps_base, which the glTF exporter
    # multiplies in (29.97 fps would play 0.1 % fast): frames / rounded rate are the file's own times
    bpy.context.scene.render.fps_base = 1.0
    bpy.ops.export_scene.gltf(filepath=out, export_format="GLB", export_yup=True, export_apply=False,
                              export_skins=True, export_morph=True, export_animations=True,
                              export_animation_mode="ACTIONS", export_force_sampling=True,
                              export_optimize_animation_size=False, export_rest_position_armature=True)


def to_fbx(source: str, out: str, fps: int) -> None:
    """The GLB's armature, meshes (skinned, their correctives as shape keys) and clip as FBX: the glTF's keys
    on whole frames at ``fps`` from frame 0 (FBX time = frame / fps), one take of the clip's frame range named
    after its animation, every bone keyed on every frame, the shape keys' weights with it, no leaf bones
    added (the joints stay the target's), the armature modifier not applied, each face's smoothing written
    (flat stays flat; engines warn where an FBX has none), textures embedded."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = fps, 1.0  # before the import, which converts time to frames
    bpy.ops.import_scene.gltf(filepath=source, bone_heuristic="BLENDER", merge_vertices=False)
    for shape in [o for o in bpy.data.objects if "glTF_not_exported" in {c.name for c in o.users_collection}]:
        bpy.data.objects.remove(shape)  # the importer's bone display shapes, not the character's
    # a skinned mesh node whose weights are animated comes in as an empty of the node's name beside a mesh
    # object 'Body.001': the empty goes (nothing hangs from it), the mesh object takes the glTF mesh's name
    for empty in [o for o in scene.objects if o.type == "EMPTY" and not o.children]:
        bpy.data.objects.remove(empty)
    for mesh in scene_objects("MESH"):
        mesh.name = mesh.data.name
    armatures = scene_objects("ARMATURE")
    if len(armatures) != 1:
        fail(f"{len(armatures)} armatures, a skeletal result has one")
    armature = armatures[0]
    action = armature.animation_data.action if armature.animation_data else None
    if action is None:
        fail("its armature has no animation")
    scene.frame_start, scene.frame_end = (round(f) for f in action.frame_range)
    scene.name = action.name.removesuffix("_" + armature.name)  # the take's name: the glTF animation's
    bpy.ops.export_scene.fbx(filepath=out, object_types={"ARMATURE", "MESH"}, use_mesh_modifiers=False,
                             add_leaf_bones=False, bake_anim=True, bake_anim_use_all_bones=True,
                             bake_anim_use_nla_strips=False, bake_anim_use_all_actions=False,
                             bake_anim_force_startend_keying=True, bake_anim_step=1.0,
                             bake_anim_simplify_factor=0.0, mesh_smooth_type="FACE", path_mode="COPY",
                             embed_textures=True)


def main(argv: list[str]) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        if argv[0] == "to-glb":
            to_glb(argv[1], argv[2])
        else:
            to_fbx(argv[1], argv[2], int(argv[3]))
    except RuntimeError as exc:  # an operator's report: "Error: ..."
        fail(str(exc).removeprefix("Error: "))
    except Exception as exc:  # the importer's own failure on what it did not expect
        fail(f"{type(exc).__name__}: {exc}")
    if not os.path.isfile(argv[2]):
        fail("Blender wrote nothing")


if __name__ == "__main__":
    main(sys.argv[1:])
    os._exit(0)  # bpy 4.2 as a module can crash in its own teardown at interpreter exit, after the work is done
