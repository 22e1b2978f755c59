"""Builds small animated scenes in Blender and exports them with Blender's own exporters (FBX, glTF, Collada), for
hyperskin's reader tests (tests/scene_test.cpp). Run headless:

    blender -b --factory-startup --python-exit-code 1 --python make_fixtures.py -- OUT_DIR

It writes, in OUT_DIR:
  skinned.fbx / skinned.glb / skinned.dae   a tube skinned to a chain of 3 bones, 20 keyframed frames at 24 fps, and
                                            a cube ("Prop") parented to the last bone (node animation)
  skinned.pc2 / skinned.mdd                 the tube's evaluated vertices, frame by frame (Blender's point-cache
                                            exporters), and skinned_rest.obj, the tube in its rest pose
  shapes.fbx / shapes.glb                   a grid with 2 shape keys whose values are keyframed, 12 frames
  static.glb                                a mesh without animation
  truth.txt                                 what the scenes hold: bones, shape keys, frames, vertices
"""
import math
import os
import sys

import bpy
from mathutils import Vector

out = sys.argv[sys.argv.index("--") + 1]
os.makedirs(out, exist_ok=True)


def clear():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def skinned_tube(frames=20, bones=3):
    """A tube along z skinned to a chain of bones with smooth weights, each bone rotating over the frames."""
    bpy.ops.mesh.primitive_cylinder_add(vertices=12, radius=0.5, depth=3.0, location=(0, 0, 1.5))
    tube = bpy.context.active_object
    tube.name = "Tube"
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=11)  # rings along the tube, so that it bends smoothly
    bpy.ops.object.mode_set(mode="OBJECT")

    bpy.ops.object.armature_add(location=(0, 0, 0))
    rig = bpy.context.active_object
    rig.name = "Rig"
    bpy.ops.object.mode_set(mode="EDIT")
    edit = rig.data.edit_bones
    edit.remove(edit[0])
    names = []
    for b in range(bones):
        bone = edit.new("bone_%d" % b)
        bone.head = (0, 0, 3.0 * b / bones)
        bone.tail = (0, 0, 3.0 * (b + 1) / bones)
        if b > 0:
            bone.parent = edit[names[-1]]
            bone.use_connect = True
        names.append(bone.name)
    bpy.ops.object.mode_set(mode="OBJECT")

    # Smooth weights by height: each bone's hat function around its centre, normalised.
    groups = [tube.vertex_groups.new(name=n) for n in names]
    for v in tube.data.vertices:
        z = (tube.matrix_world @ v.co).z
        raw = [max(0.0, 1.0 - abs(z - 3.0 * (b + 0.5) / bones) / (3.0 / bones)) for b in range(bones)]
        total = sum(raw) or 1.0
        for b, w in enumerate(raw):
            if w > 0:
                groups[b].add([v.index], w / total, "REPLACE")
    mod = tube.modifiers.new("Armature", "ARMATURE")
    mod.object = rig
    tube.parent = rig

    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.fps = 24
    for f in range(1, frames + 1):
        for b, name in enumerate(names):
            pb = rig.pose.bones[name]
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = (0.5 * math.sin(0.3 * f + b), 0.3 * math.cos(0.2 * f + 2 * b), 0.2 * math.sin(0.1 * f))
            pb.keyframe_insert("rotation_euler", frame=f)
            rig.location = (0.1 * math.sin(0.2 * f), 0, 0)
        rig.keyframe_insert("location", frame=f)

    # A prop that moves rigidly with the last bone (parented to it: node animation, not skinning).
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0.6, 0, 2.5))
    prop = bpy.context.active_object
    prop.name = "Prop"
    matrix = prop.matrix_world.copy()
    prop.parent = rig
    prop.parent_type = "BONE"
    prop.parent_bone = names[-1]
    bpy.context.view_layer.update()
    prop.matrix_world = matrix
    return tube, rig


def shape_key_grid(frames=12):
    """A grid with two animated shape keys (morph targets)."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=8, size=2.0)
    grid = bpy.context.active_object
    grid.name = "Face"
    grid.shape_key_add(name="Basis")
    keys = [grid.shape_key_add(name="Smile"), grid.shape_key_add(name="Frown")]
    for k, key in enumerate(keys):
        for i, point in enumerate(key.data):
            co = point.co
            point.co = co + Vector((0, 0, 0.3 * math.sin((k + 1) * co.x * 2) * math.cos(co.y)))
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.fps = 24
    for f in range(1, frames + 1):
        for k, key in enumerate(keys):
            key.value = 0.5 + 0.5 * math.sin(0.5 * f + 2 * k)
            key.keyframe_insert("value", frame=f)
    return grid


def export_all(stem, formats):
    if "fbx" in formats:
        bpy.ops.export_scene.fbx(filepath=os.path.join(out, stem + ".fbx"), bake_anim=True, add_leaf_bones=False)
    if "glb" in formats:
        bpy.ops.export_scene.gltf(filepath=os.path.join(out, stem + ".glb"), export_format="GLB")
    if "dae" in formats:
        bpy.ops.wm.collada_export(filepath=os.path.join(out, stem + ".dae"), include_animations=True)


clear()
tube, rig = skinned_tube()
skinned_vertices = len(tube.data.vertices)
export_all("skinned", ["fbx", "glb", "dae"])

# The tube alone as point caches, with its rest pose as an OBJ (Blender's own exporters, world coordinates, no
# change of axes).
for addon in ("io_export_pc2", "io_shape_mdd"):
    bpy.ops.preferences.addon_enable(module=addon)
bpy.ops.object.select_all(action="DESELECT")
tube.select_set(True)
bpy.context.view_layer.objects.active = tube
bpy.ops.export_shape.pc2(filepath=os.path.join(out, "skinned.pc2"), rot_x90=False, world_space=True,
                         apply_modifiers=True, range_start=1, range_end=20, sampling="1")
bpy.ops.export_shape.mdd(filepath=os.path.join(out, "skinned.mdd"), fps=24, frame_start=1, frame_end=20)
rig.data.pose_position = "REST"
bpy.context.scene.frame_set(1)
bpy.ops.wm.obj_export(filepath=os.path.join(out, "skinned_rest.obj"), export_selected_objects=True,
                      apply_modifiers=True, forward_axis="Y", up_axis="Z", export_materials=False,
                      export_normals=False, export_uv=True)
rig.data.pose_position = "POSE"

clear()
grid = shape_key_grid()
grid_vertices = len(grid.data.vertices)
export_all("shapes", ["fbx", "glb"])

clear()
bpy.ops.mesh.primitive_monkey_add()
export_all("static", ["glb"])

with open(os.path.join(out, "truth.txt"), "w") as f:
    f.write("skinned bones 3 frames 20 vertices %d prop 8\n" % skinned_vertices)
    f.write("shapes keys 2 frames 12 vertices %d\n" % grid_vertices)
print("fixtures written to", out)
