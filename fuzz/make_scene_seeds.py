"""Seed inputs for the scene fuzz targets, written by Blender's own exporters (so that the fuzzers start from what real
files look like): a cube skinned to two bones over three frames, as glTF (fuzz/corpus/gltf_scene), FBX and Collada
(fuzz/corpus/assimp_scene, each with the one-byte prefix fuzz_assimp_scene reads its format from), and as PC2 and
MDD caches (fuzz/corpus/point_cache, with the one-byte prefix fuzz_point_cache reads its format from). Run once, from
the repository root:

    blender -b --factory-startup --python-exit-code 1 --python fuzz/make_scene_seeds.py
"""
import os
import tempfile

import bpy

root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus")
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 0, 0.5))
cube = bpy.context.active_object
bpy.ops.object.armature_add(location=(0, 0, 0))
rig = bpy.context.active_object
bpy.ops.object.mode_set(mode="EDIT")
bone = rig.data.edit_bones[0]
bone.tail = (0, 0, 0.5)
top = rig.data.edit_bones.new("top")
top.head, top.tail, top.parent = (0, 0, 0.5), (0, 0, 1.0), bone
bpy.ops.object.mode_set(mode="OBJECT")
low, high = cube.vertex_groups.new(name=bone.name), cube.vertex_groups.new(name="top")
for v in cube.data.vertices:
    (high if v.co.z > 0 else low).add([v.index], 1.0, "REPLACE")
cube.modifiers.new("Armature", "ARMATURE").object = rig
cube.parent = rig
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, 3
for f in (1, 2, 3):
    pb = rig.pose.bones["top"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.3 * f, 0, 0)
    pb.keyframe_insert("rotation_euler", frame=f)

tmp = tempfile.mkdtemp()
bpy.ops.export_scene.gltf(filepath=os.path.join(root, "gltf_scene", "blender_cube.glb"), export_format="GLB")
bpy.ops.export_scene.gltf(filepath=os.path.join(root, "gltf_scene", "blender_cube.gltf"), export_format="GLTF_EMBEDDED")
for ext, prefix in (("fbx", b"\x00"), ("dae", b"\x01")):
    path = os.path.join(tmp, "cube." + ext)
    if ext == "fbx":
        bpy.ops.export_scene.fbx(filepath=path, bake_anim=True, add_leaf_bones=False)
    else:
        bpy.ops.wm.collada_export(filepath=path, include_animations=True)
    with open(path, "rb") as f, open(os.path.join(root, "assimp_scene", "blender_cube." + ext), "wb") as out:
        out.write(prefix + f.read())
for addon in ("io_export_pc2", "io_shape_mdd"):
    bpy.ops.preferences.addon_enable(module=addon)
bpy.ops.object.select_all(action="DESELECT")
cube.select_set(True)
bpy.context.view_layer.objects.active = cube
bpy.ops.export_shape.pc2(filepath=os.path.join(tmp, "cube.pc2"), world_space=True, range_start=1, range_end=3)
bpy.ops.export_shape.mdd(filepath=os.path.join(tmp, "cube.mdd"), fps=24, frame_start=1, frame_end=3)
for ext, prefix in (("pc2", b"\x00"), ("mdd", b"\x01")):
    with open(os.path.join(tmp, "cube." + ext), "rb") as f, open(os.path.join(root, "point_cache", "blender_cube." + ext), "wb") as out:
        out.write(prefix + f.read())
