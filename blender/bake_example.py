"""Bakes an animated mesh of a .blend file into a skeleton and exports it for a game engine, without opening Blender's
window (the README's Blender example; the test suite runs it):

    PYTHONPATH=build/python blender -b scene.blend --python-use-system-env \
        --python blender/bake_example.py -- OBJECT OUT.fbx
"""
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the folder that holds the add-on's package
import hyperskin_blender  # noqa: E402

hyperskin_blender.register()
name, out = sys.argv[sys.argv.index("--") + 1:][:2]
obj = bpy.data.objects[name]
bpy.context.view_layer.objects.active = obj
settings = bpy.context.scene.hyperskin
settings.handles, settings.max_influences, settings.rigid = 8, 4, True
if bpy.ops.object.hyperskin_bake() != {"FINISHED"}:
    sys.exit("the bake failed")
# The skeleton and the skinned copy, as FBX with the baked action (Unity, Unreal and Godot import it as is).
bpy.ops.object.select_all(action="DESELECT")
for o in (bpy.data.objects[name + "_skeleton"], bpy.data.objects[name + "_baked"]):
    o.select_set(True)
# Every frame keyed (no curve simplification): the engine plays exactly what was baked.
bpy.ops.export_scene.fbx(filepath=out, use_selection=True, bake_anim=True, bake_anim_use_all_actions=False,
                         bake_anim_use_nla_strips=False, bake_anim_simplify_factor=0.0, add_leaf_bones=False)
print("baked %s: E_RMS %.4g, written to %s" % (name, bpy.data.objects[name + "_skeleton"]["hyperskin_e_rms"], out))
