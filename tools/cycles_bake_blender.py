"""Run with Blender 5's Python module (tools/.venv-bpy) by tools/cycles_bake.py: bakes Cycles' DIFFUSE pass (DIRECT + INDIRECT, no
COLOR: irradiance / π) of a baked glTF into images of its lightmaps' sizes on its lightmap UVs,
with every material replaced by the Lambertian model bake and tools/reference.py use (front faces
reflect, back faces absorb).

    tools/.venv-bpy/bin/python tools/cycles_bake_blender.py BAKED.gltf OUT_DIR SAMPLES SKY_R SKY_G SKY_B

Writes OUT_DIR/<material index>.npy (H×W×3 float32, top row first) per baked material and OUT_DIR/timing.json (seconds spent in
the bake operator). Emitters are made one-sided (Cycles mesh emission is two-sided; bake's is
front-only).
"""
import json
import os
import sys
import time
import warnings

import numpy

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    if not hasattr(numpy, "bool"):
        numpy.bool = bool

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import blender_preview  # noqa: E402  (tagged import: Blender material ↔ glTF material)

args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
path, out_dir, samples = os.path.abspath(args[0]), os.path.abspath(args[1]), int(args[2])
sky = [float(x) for x in args[3:6]]
os.makedirs(out_dir, exist_ok=True)
doc, raw = blender_preview.read_document(path)
index_of = blender_preview.import_tagged(path, doc, raw)

images = {}
for mat, gi in index_of.items():
    if not mat.use_nodes:
        continue
    moz = doc["materials"][gi].get("extensions", {}).get("MOZ_lightmap")
    if not moz:
        continue
    tex = doc["textures"][moz["index"]]
    uri = doc["images"][tex["source"]]["uri"]
    import urllib.parse

    probe = bpy.data.images.load(os.path.join(os.path.dirname(path), urllib.parse.unquote(uri)))
    w, h = probe.size
    bpy.data.images.remove(probe)
    if gi not in images:
        images[gi] = bpy.data.images.new(f"cycles_{gi}", w, h, float_buffer=True, alpha=False)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    node = nodes.new("ShaderNodeTexImage")
    node.image = images[gi]
    nodes.active = node
    # The Lambertian model bake and the reference use: diffuse reflectance base colour factor ×
    # (1 − metallic factor), front-only emission of emissive factor × strength, nothing glossy.
    gm = doc["materials"][gi]
    pbr = gm.get("pbrMetallicRoughness", {})
    rho = [c * (1.0 - float(pbr.get("metallicFactor", 1.0))) for c in pbr.get("baseColorFactor", [1, 1, 1, 1])[:3]]
    strength = gm.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    emission = [c * strength for c in gm.get("emissiveFactor", [0, 0, 0])]
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    # A channel of reflectance 0 would make the pass 0/0 (Cycles divides the colour out): 1e-3
    # there adds under 0.1 % of that channel's light and keeps the pass defined.
    diffuse.inputs["Color"].default_value = (*[min(max(c, 1e-3), 1.0) for c in rho], 1.0)
    diffuse.inputs["Roughness"].default_value = 0.0
    # Back faces absorb, as in bake and the reference (Blender's surfaces are two-sided: a level's
    # one-sided walls reflected light from behind and put Cycles 16 % above the reference on pandora).
    black = nodes.new("ShaderNodeBsdfDiffuse")
    black.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    sides = nodes.new("ShaderNodeMixShader")
    links.new(nodes.new("ShaderNodeNewGeometry").outputs["Backfacing"], sides.inputs["Fac"])
    links.new(diffuse.outputs["BSDF"], sides.inputs[1])
    links.new(black.outputs["BSDF"], sides.inputs[2])
    surface = sides.outputs["Shader"]
    if max(emission) > 0:
        light = nodes.new("ShaderNodeEmission")
        light.inputs["Color"].default_value = (*emission, 1.0)
        geo = nodes.new("ShaderNodeNewGeometry")
        invert = nodes.new("ShaderNodeMath")
        invert.operation = "SUBTRACT"
        invert.inputs[0].default_value = 1.0
        links.new(geo.outputs["Backfacing"], invert.inputs[1])
        links.new(invert.outputs["Value"], light.inputs["Strength"])
        add = nodes.new("ShaderNodeAddShader")
        links.new(surface, add.inputs[0])
        links.new(light.outputs["Emission"], add.inputs[1])
        surface = add.outputs["Shader"]
    blender_preview.set_surface(mat.node_tree, surface)

for ob in bpy.context.scene.objects:
    if ob.type != "MESH":
        continue
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    for slot in ob.material_slots:
        if slot.material in index_of:
            moz = doc["materials"][index_of[slot.material]].get("extensions", {}).get("MOZ_lightmap", {})
            name = blender_preview.uv_map_name(moz.get("texCoord", 1))
            if name in ob.data.uv_layers:
                ob.data.uv_layers.active = ob.data.uv_layers[name]

scene = bpy.context.scene
world = bpy.data.worlds.new("sky")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs["Color"].default_value = (sky[0], sky[1], sky[2], 1.0)
scene.world = world
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = samples
scene.cycles.use_adaptive_sampling = False
scene.cycles.use_denoising = False
scene.cycles.max_bounces = 1024
scene.cycles.diffuse_bounces = 1024
scene.cycles.sample_clamp_direct = 0.0
scene.cycles.sample_clamp_indirect = 0.0
scene.render.bake.use_pass_direct = True
scene.render.bake.use_pass_indirect = True
scene.render.bake.use_pass_color = False
scene.render.bake.margin = 4
t0 = time.perf_counter()
bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT"}, margin=4, use_clear=True, target="IMAGE_TEXTURES")
seconds = time.perf_counter() - t0
# The pixels themselves, not Image.save(): that writes the float buffer through the image's
# colour space (sRGB-encoded values in the EXR: two unit squares read back 2.4 times too bright).
for gi, img in images.items():
    w, h = img.size
    px = numpy.array(img.pixels[:], dtype=numpy.float32).reshape(h, w, 4)[::-1, :, :3]
    numpy.save(os.path.join(out_dir, f"{gi}.npy"), numpy.ascontiguousarray(px))
with open(os.path.join(out_dir, "timing.json"), "w") as f:
    json.dump({"seconds": seconds, "samples": samples}, f)
