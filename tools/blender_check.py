"""Loads a glTF in Blender (headless) and dumps what a user would check, as JSON.

Blender 3.4:  blender -b --factory-startup --python tools/blender_check.py -- SCENE.gltf OUT.json
Blender 5:    python -c 'import bpy' works in a venv with `pip install bpy==5.0.1`; then
              python tools/blender_check.py SCENE.gltf OUT.json

OUT.json lists every object (name, mesh, materials, UV maps and the loop UVs of each map), the
material names, and every MOZ_lightmap image opened by its uri (size, float or not, and the path of
a raw little-endian float32 RGBA dump of its pixels, rows bottom-up as Blender stores them).
"""
import json
import os
import sys

import struct
import warnings

import numpy

# Blender 3.4's glTF importer still uses numpy.bool, removed in numpy 1.24.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    if not hasattr(numpy, "bool"):
        numpy.bool = bool

import bpy

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
scene_path, out_path = os.path.abspath(args[0]), os.path.abspath(args[1])

bpy.ops.wm.read_factory_settings(use_empty=True)
result = bpy.ops.import_scene.gltf(filepath=scene_path)
report = {"blender": bpy.app.version_string, "import": list(result), "objects": [], "materials": [], "images": []}

for ob in bpy.data.objects:
    entry = {"name": ob.name, "type": ob.type, "mesh": None, "materials": [], "uv_maps": {}}
    if ob.type == "MESH":
        me = ob.data
        entry["mesh"] = me.name
        entry["materials"] = [m.name if m else None for m in me.materials]
        for layer in me.uv_layers:
            uv = numpy.zeros(len(layer.data) * 2, dtype=numpy.float32)
            layer.data.foreach_get("uv", uv)
            entry["uv_maps"][layer.name] = uv.reshape(-1, 2).tolist()
    report["objects"].append(entry)
report["materials"] = [m.name for m in bpy.data.materials]

with open(scene_path, "rb") as f:
    raw = f.read()
if raw[:4] == b"glTF":
    (json_len,) = struct.unpack_from("<I", raw, 12)
    doc = json.loads(raw[20 : 20 + json_len])
else:
    doc = json.loads(raw)
base = os.path.dirname(scene_path)
seen = set()
for mat in doc.get("materials", []):
    moz = mat.get("extensions", {}).get("MOZ_lightmap")
    if not moz:
        continue
    tex = doc["textures"][moz["index"]]
    uri = doc["images"][tex["source"]]["uri"]
    if uri in seen:
        continue
    seen.add(uri)
    from urllib.parse import unquote

    path = os.path.join(base, unquote(uri))
    img = bpy.data.images.load(path)
    w, h = img.size
    px = numpy.zeros(w * h * 4, dtype=numpy.float32)
    img.pixels.foreach_get(px)
    dump = out_path + "." + str(len(report["images"])) + ".f32"
    px.tofile(dump)
    report["images"].append(
        {"material": mat.get("name"), "uri": uri, "width": w, "height": h, "float": bool(img.is_float), "pixels": dump}
    )

with open(out_path, "w") as f:
    json.dump(report, f)
print("blender_check: wrote", out_path)
