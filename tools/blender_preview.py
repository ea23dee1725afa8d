"""Shows a bake in Blender: imports the baked glTF, wires each material's MOZ_lightmap into it, and
optionally renders the preview picture headless or saves a .blend.

    blender -b --factory-startup --python tools/blender_preview.py -- baked/Scene.gltf \
        [--render OUT.png] [--save OUT.blend] [--samples 16] [--group NAME=VALUE ...]
    blender --python tools/blender_preview.py -- baked/Scene.gltf      (opens it to look around)

Each baked material becomes what an engine draws with a lightmap and no other light:
emission = base colour × (1 − metallic) × (1 − transmission factor) × lightmap × intensity / π
+ the material's own emission (metallic as Blender's importer wires it: the factor × the
metallicRoughness texture's blue channel), read through the lightmap UV map (TEXCOORD_1 is "UVMap.001"
after Blender's import); a KHR_materials_transmission material also lets what lies behind it
show through, dimmed by base colour × transmission × (1 − metallic) (its factors: a transmission
texture is not read). Single-sided materials are see-through from behind, as glTF viewers cull
back faces (a transmissive one still dims). EXR lightmaps are read as linear data,
the PNG lightmaps of a --web variant as sRGB. The viewport's Material Preview and Rendered modes
then show the bake.

A material with a direction map (MOZ_lightmap.extras.direction, for normal-mapped materials) and
a normal map the importer wired in shades as preview.png does: lightmap × max(0, n·d) /
max(0.05, nᵍ·d), n the normal-mapped normal, nᵍ the surface's own, d the direction map's
2·texel − 1 turned to Blender's axes.

A bake with --light-groups (report.json's light_groups) is wired as the sum of each group's
lightmap times a slider: the scene's custom property bake_group_<name> (Scene properties >
Custom Properties, 0 to 10, 1 at first: all at 1 is the full lightmap), which a driver feeds into
every material; move one to dim or brighten that group's lights, emitters or sky. --group NAME=VALUE
sets a slider from the command line (for --render and --save).

--render uses the camera and exposure that `bake` stored in report.json (beside the glTF) for
preview.png, the "Standard" view transform, Cycles on the CPU with a 1-pixel box filter, and a
world of the bake's uniform --sky (a --sky-exr map is not reproduced): the render is the same
picture as preview.png, made by another renderer.
"""
import json
import math
import os
import re
import struct
import sys
import tempfile
import urllib.parse
import warnings

import numpy

# Blender 3.4's glTF importer still uses numpy.bool, removed in numpy 1.24.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    if not hasattr(numpy, "bool"):
        numpy.bool = bool

import bpy
from mathutils import Matrix


# preview::LIGHTING_ONLY_GREY: the grey a lighting-only preview.png draws every surface in.
LIGHTING_ONLY_GREY = 0.8


def parse_args(argv):
    args = argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]
    opts = {"scene": None, "render": None, "save": None, "samples": 16, "groups": {}}
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--group":
            name, _, k = (args[i + 1] if i + 1 < len(args) else "").partition("=")
            try:
                opts["groups"][name] = float(k)
            except ValueError:
                sys.exit(f"blender_preview: --group needs NAME=VALUE, got {args[i + 1:i + 2]}")
            i += 2
        elif a in ("--render", "--save", "--samples"):
            if i + 1 >= len(args):
                sys.exit(f"blender_preview: {a} needs a value")
            opts[a[2:]] = args[i + 1]
            i += 2
        elif opts["scene"] is None:
            opts["scene"] = os.path.abspath(a)
            i += 1
        else:
            sys.exit(f"blender_preview: unexpected argument {a}")
    if opts["scene"] is None:
        sys.exit("blender_preview: give the baked .gltf or .glb")
    opts["samples"] = int(opts["samples"])
    return opts


def read_document(path):
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:4] == b"glTF":
        (json_len,) = struct.unpack_from("<I", raw, 12)
        return json.loads(raw[20 : 20 + json_len]), raw
    return json.loads(raw), None


def tagged_copy(path, doc, raw, folder):
    """A copy of the document whose materials are named by index (so each Blender material can be
    told apart whatever the file names them) and whose relative uris point back at the originals."""
    doc = json.loads(json.dumps(doc))
    base = os.path.dirname(path)
    for i, m in enumerate(doc.get("materials", [])):
        m["name"] = f"__bake_material_{i}"
    for key in ("buffers", "images"):
        for item in doc.get(key, []):
            uri = item.get("uri")
            if uri and not uri.startswith("data:"):
                item["uri"] = urllib.parse.quote(os.path.join(base, urllib.parse.unquote(uri)))
    if raw is None:
        out = os.path.join(folder, "scene.gltf")
        with open(out, "w") as f:
            json.dump(doc, f)
        return out
    (json_len,) = struct.unpack_from("<I", raw, 12)
    rest = raw[20 + json_len :]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I", len(text)) + b"JSON" + text + rest
    out = os.path.join(folder, "scene.glb")
    with open(out, "wb") as f:
        f.write(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    return out


def import_tagged(path, doc, raw):
    """Imports the glTF at `path` into an empty Blender and returns {Blender material: glTF
    material index} (Blender may make several materials of one glTF material, and glTF names
    need not be unique, so the import reads a copy whose materials are named by index). Images
    the import read from the temporary copy are packed."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with tempfile.TemporaryDirectory() as tmp:
        bpy.ops.import_scene.gltf(filepath=tagged_copy(path, doc, raw, tmp))
        for img in bpy.data.images:
            if img.filepath and os.path.abspath(bpy.path.abspath(img.filepath)).startswith(tmp):
                img.pack()
    found = {}
    for mat in bpy.data.materials:
        m = re.match(r"^__bake_material_(\d+)(\.\d+)?$", mat.name)
        if m:
            found[mat] = int(m.group(1))
    return found


def set_surface(tree, socket):
    """Makes `socket` the active material output's surface, replacing what was linked there."""
    output = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    if output is None:
        output = tree.nodes.new("ShaderNodeOutputMaterial")
    for link in list(tree.links):
        if link.to_node == output and link.to_socket.name == "Surface":
            tree.links.remove(link)
    tree.links.new(socket, output.inputs["Surface"])


def source_of(tree, socket):
    """(linked output socket, None) when `socket` is linked, else (None, its default value)."""
    for link in tree.links:
        if link.to_socket == socket:
            return link.from_socket, None
    return None, socket.default_value


def feed(tree, value_socket, target):
    src, val = value_socket
    if src is not None:
        tree.links.new(src, target)
    else:
        target.default_value = tuple(val)[:3] if hasattr(val, "__len__") else (val, val, val)


def feed_value(tree, value_socket, target):
    """Links a scalar source into `target`, or sets its default value."""
    src, val = value_socket
    if src is not None:
        tree.links.new(src, target)
    else:
        target.default_value = float(val)


def drive(node, prop):
    """Drives a Value node by the scene's custom property `prop` (an averaging driver of one
    variable: no Python expression, so it runs without auto-run scripts)."""
    node.outputs[0].default_value = float(bpy.context.scene[prop])
    fc = node.outputs[0].driver_add("default_value")
    d = fc.driver
    d.type = "AVERAGE"
    v = d.variables.new()
    v.name = "k"
    v.type = "SINGLE_PROP"
    v.targets[0].id_type = "SCENE"
    v.targets[0].id = bpy.context.scene
    v.targets[0].data_path = f'["{prop}"]'


def wire(mat, moz, image, uv_name, double_sided, transmission, groups=(), direction=None, grey=None):
    """Wires `image` (or, with light `groups`, the sum of each group's lightmap image scaled by its
    slider: (image, scene property) pairs) into `mat` as preview.png draws it; with a `direction`
    map image and a normal map wired into the material, the lightmap is rebalanced by it. With
    `grey` (a lighting-only preview: report.json's pictures.preview.lighting_only) every surface
    reflects that grey, as preview.png draws it then."""
    tree = mat.node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
    base = (None, (1.0, 1.0, 1.0, 1.0))
    emission = (None, (0.0, 0.0, 0.0, 1.0))
    strength = (None, 0.0)
    metallic = (None, 1.0)
    if bsdf is not None:
        base = source_of(tree, bsdf.inputs["Base Color"])
        # The importer wires metallicFactor × the metallicRoughness texture's blue channel here.
        metallic = source_of(tree, bsdf.inputs["Metallic"])
        em_name = "Emission Color" if "Emission Color" in bsdf.inputs else "Emission"
        emission = source_of(tree, bsdf.inputs[em_name])
        if "Emission Strength" in bsdf.inputs:
            strength = source_of(tree, bsdf.inputs["Emission Strength"])
        else:
            strength = (None, 1.0)
    if grey is not None:
        base, metallic = (None, (grey, grey, grey, 1.0)), (None, 0.0)

    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_name

    def texture(img, label):
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = img
        tex.interpolation = "Linear"
        tex.extension = "EXTEND"
        tex.label = label
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        return tex.outputs["Color"]

    if groups:
        # Σ k_g · lightmap_g: the groups sum to the full lightmap, each slider scales its sources.
        light = None
        for img, prop in groups:
            k = nodes.new("ShaderNodeValue")
            k.label = prop
            drive(k, prop)
            part = nodes.new("ShaderNodeVectorMath")
            part.operation = "SCALE"
            links.new(texture(img, "lightmap " + prop), part.inputs[0])
            links.new(k.outputs["Value"], part.inputs["Scale"])
            if light is None:
                light = part.outputs["Vector"]
            else:
                add = nodes.new("ShaderNodeVectorMath")
                add.operation = "ADD"
                links.new(light, add.inputs[0])
                links.new(part.outputs["Vector"], add.inputs[1])
                light = add.outputs["Vector"]
    else:
        light = texture(image, "lightmap")

    normal = source_of(tree, bsdf.inputs["Normal"])[0] if bsdf is not None else None
    if direction is not None and normal is not None:
        # irradiance × max(0, n·d) / max(ε, nᵍ·d): n the normal-mapped normal (the importer's
        # Normal Map node), nᵍ the surface's own, d = 2·texel − 1 turned from glTF's +Y up to
        # Blender's +Z up, as preview.png shades it.
        d = nodes.new("ShaderNodeVectorMath")
        d.operation = "MULTIPLY_ADD"
        links.new(texture(direction, "direction"), d.inputs[0])
        d.inputs[1].default_value = (2.0, 2.0, 2.0)
        d.inputs[2].default_value = (-1.0, -1.0, -1.0)
        xyz = nodes.new("ShaderNodeSeparateXYZ")
        links.new(d.outputs["Vector"], xyz.inputs["Vector"])
        flip = nodes.new("ShaderNodeMath")
        flip.operation = "MULTIPLY"
        links.new(xyz.outputs["Z"], flip.inputs[0])
        flip.inputs[1].default_value = -1.0
        world = nodes.new("ShaderNodeCombineXYZ")
        links.new(xyz.outputs["X"], world.inputs["X"])
        links.new(flip.outputs["Value"], world.inputs["Y"])
        links.new(xyz.outputs["Y"], world.inputs["Z"])
        surface_normal = nodes.new("ShaderNodeNewGeometry")
        factor = None
        for src, floor in ((normal, 0.0), (surface_normal.outputs["Normal"], 0.05)):
            dot = nodes.new("ShaderNodeVectorMath")
            dot.operation = "DOT_PRODUCT"
            links.new(src, dot.inputs[0])
            links.new(world.outputs["Vector"], dot.inputs[1])
            clamp = nodes.new("ShaderNodeMath")
            clamp.operation = "MAXIMUM"
            links.new(dot.outputs["Value"], clamp.inputs[0])
            clamp.inputs[1].default_value = floor
            if factor is None:
                factor = clamp
            else:
                ratio = nodes.new("ShaderNodeMath")
                ratio.operation = "DIVIDE"
                links.new(factor.outputs["Value"], ratio.inputs[0])
                links.new(clamp.outputs["Value"], ratio.inputs[1])
                factor = ratio
        rebalanced = nodes.new("ShaderNodeVectorMath")
        rebalanced.operation = "SCALE"
        links.new(light, rebalanced.inputs[0])
        links.new(factor.outputs["Value"], rebalanced.inputs["Scale"])
        light = rebalanced.outputs["Vector"]

    albedo_times_light = nodes.new("ShaderNodeVectorMath")
    albedo_times_light.operation = "MULTIPLY"
    feed(tree, base, albedo_times_light.inputs[0])
    links.new(light, albedo_times_light.inputs[1])
    scaled = nodes.new("ShaderNodeVectorMath")
    scaled.operation = "SCALE"
    links.new(albedo_times_light.outputs["Vector"], scaled.inputs[0])
    # The bake's diffuse reflectance is base colour × (1 − metallic) × (1 − transmission), the
    # metallic share read at each point where a texture gives it.
    dielectric = nodes.new("ShaderNodeMath")
    dielectric.operation = "SUBTRACT"
    dielectric.use_clamp = True
    dielectric.inputs[0].default_value = 1.0
    feed_value(tree, metallic, dielectric.inputs[1])
    diffuse = nodes.new("ShaderNodeMath")
    diffuse.operation = "MULTIPLY"
    links.new(dielectric.outputs["Value"], diffuse.inputs[0])
    diffuse.inputs[1].default_value = float(moz.get("intensity", 1.0)) * (1.0 - transmission) / math.pi
    links.new(diffuse.outputs["Value"], scaled.inputs["Scale"])

    own = nodes.new("ShaderNodeVectorMath")
    own.operation = "SCALE"
    feed(tree, emission, own.inputs[0])
    if strength[0] is not None:
        links.new(strength[0], own.inputs["Scale"])
    else:
        own.inputs["Scale"].default_value = float(strength[1])
    total = nodes.new("ShaderNodeVectorMath")
    total.operation = "ADD"
    links.new(scaled.outputs["Vector"], total.inputs[0])
    links.new(own.outputs["Vector"], total.inputs[1])

    shader = nodes.new("ShaderNodeEmission")
    shader.inputs["Strength"].default_value = 1.0
    links.new(total.outputs["Vector"], shader.inputs["Color"])
    surface = shader.outputs["Emission"]
    passing = None
    if transmission > 0.0:
        # KHR_materials_transmission: what lies behind shows through, dimmed by
        # τ = base colour × transmission × (1 − metallic), as preview.png draws it.
        share = nodes.new("ShaderNodeMath")
        share.operation = "MULTIPLY"
        links.new(dielectric.outputs["Value"], share.inputs[0])
        share.inputs[1].default_value = transmission
        tau = nodes.new("ShaderNodeVectorMath")
        tau.operation = "SCALE"
        feed(tree, base, tau.inputs[0])
        links.new(share.outputs["Value"], tau.inputs["Scale"])
        passing = nodes.new("ShaderNodeBsdfTransparent")
        links.new(tau.outputs["Vector"], passing.inputs["Color"])
        both = nodes.new("ShaderNodeAddShader")
        links.new(surface, both.inputs[0])
        links.new(passing.outputs["BSDF"], both.inputs[1])
        surface = both.outputs["Shader"]
    if not double_sided:
        geometry = nodes.new("ShaderNodeNewGeometry")
        # A single-sided surface seen from behind is culled, but a pane's back still dims.
        clear = nodes.new("ShaderNodeBsdfTransparent")
        if passing is not None:
            links.new(tau.outputs["Vector"], clear.inputs["Color"])
        mix = nodes.new("ShaderNodeMixShader")
        links.new(geometry.outputs["Backfacing"], mix.inputs["Fac"])
        links.new(surface, mix.inputs[1])
        links.new(clear.outputs["BSDF"], mix.inputs[2])
        surface = mix.outputs["Shader"]
    set_surface(tree, surface)
    mat.use_backface_culling = not double_sided


def uv_map_name(index):
    return "UVMap" if index == 0 else f"UVMap.{index:03d}"


def to_blender(v):
    """glTF (+Y up) → Blender (+Z up), as Blender's importer converts."""
    return (v[0], -v[2], v[1])


def set_camera(view, scene, extent):
    data = bpy.data.cameras.new("bake preview")
    cam = bpy.data.objects.new("bake preview", data)
    scene.collection.objects.link(cam)
    r, u, b, p = (to_blender(view[k]) for k in ("right", "up", "back", "position"))
    cam.matrix_world = Matrix(
        ((r[0], u[0], b[0], p[0]), (r[1], u[1], b[1], p[1]), (r[2], u[2], b[2], p[2]), (0.0, 0.0, 0.0, 1.0))
    )
    data.sensor_fit = "VERTICAL"
    proj = view["projection"]
    if "perspective" in proj:
        data.type = "PERSP"
        data.angle_y = proj["perspective"]["yfov"]
    else:
        data.type = "ORTHO"
        data.ortho_scale = 2.0 * proj["orthographic"]["ymag"]
    distance = math.dist(p, (0.0, 0.0, 0.0))
    data.clip_start = max(1e-6, extent * 1e-6)
    data.clip_end = (distance + extent) * 4.0 + 1.0
    scene.camera = cam
    scene.render.resolution_x = view["width"]
    scene.render.resolution_y = view["height"]
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0


def main():
    opts = parse_args(sys.argv)
    path = opts["scene"]
    doc, raw = read_document(path)
    base = os.path.dirname(path)
    materials = doc.get("materials", [])
    report_path = os.path.join(base, "report.json")
    report = None
    if os.path.exists(report_path):
        with open(report_path) as f:
            report = json.load(f)
    # Light groups (--light-groups): a slider per group, a scene custom property from 0 to 10.
    groups = (report or {}).get("light_groups") or []
    lightmap_index = {m.get("lightmap"): k for k, m in enumerate((report or {}).get("materials", []))}
    imported = import_tagged(path, doc, raw)
    unknown = set(opts["groups"]) - {g["name"] for g in groups}
    if unknown:
        sys.exit(f"blender_preview: no light group {', '.join(sorted(unknown))} in {report_path}")
    for g in groups:
        prop = "bake_group_" + g["name"]
        bpy.context.scene[prop] = opts["groups"].get(g["name"], 1.0)
        bpy.context.scene.id_properties_ui(prop).update(min=0.0, max=10.0, soft_min=0.0, soft_max=10.0)
    # The grey bake's preview draws every surface in where the materials reflect almost nothing.
    lighting_only = ((report or {}).get("pictures") or {}).get("preview") or {}
    grey = LIGHTING_ONLY_GREY if lighting_only.get("lighting_only") else None
    wired = 0
    for mat, gi in imported.items():
        gm = materials[gi]
        mat.name = gm.get("name") or "Material"
        moz = gm.get("extensions", {}).get("MOZ_lightmap")
        if not moz or not mat.use_nodes:
            continue
        source = doc["textures"][moz["index"]]["source"]
        uri = urllib.parse.unquote(doc["images"][source]["uri"])
        image = bpy.data.images.load(os.path.join(base, uri), check_existing=True)
        image.colorspace_settings.name = "sRGB" if uri.lower().endswith(".png") else "Non-Color"
        t = gm.get("extensions", {}).get("KHR_materials_transmission", {}).get("transmissionFactor", 0.0)
        t = min(max(float(t), 0.0), 1.0)
        sided = bool(gm.get("doubleSided", False))
        parts = []
        k = lightmap_index.get(uri)
        if groups and k is not None:
            for g in groups:
                img = bpy.data.images.load(os.path.join(base, g["files"][k]), check_existing=True)
                img.colorspace_settings.name = "Non-Color"
                parts.append((img, "bake_group_" + g["name"]))
        direction = None
        dir_ref = moz.get("extras", {}).get("direction")
        if dir_ref is not None:
            dir_uri = urllib.parse.unquote(doc["images"][doc["textures"][dir_ref["index"]]["source"]]["uri"])
            direction = bpy.data.images.load(os.path.join(base, dir_uri), check_existing=True)
            direction.colorspace_settings.name = "Non-Color"
        wire(mat, moz, image, uv_map_name(moz.get("texCoord", 1)), sided, t, parts, direction, grey)
        wired += 1
    print(f"blender_preview: {wired} material(s) wired to their lightmaps")
    if groups:
        names = ", ".join("bake_group_" + g["name"] for g in groups)
        print(f"blender_preview: {len(groups)} light group slider(s) in Scene properties > Custom Properties: {names}")

    scene = bpy.context.scene
    if opts["render"]:
        if report is None:
            sys.exit(f"blender_preview: {report_path} not found (needed for the camera and exposure)")
        preview = (report.get("pictures") or {}).get("preview")
        if not preview:
            sys.exit("blender_preview: the bake wrote no preview.png (--no-preview), so it stored no camera")
        corners = [ob.matrix_world @ v.co for ob in scene.objects if ob.type == "MESH" for v in ob.data.vertices]
        lo = [min(c[k] for c in corners) for k in range(3)] if corners else [0.0] * 3
        hi = [max(c[k] for c in corners) for k in range(3)] if corners else [0.0] * 3
        set_camera(preview["view"], scene, math.dist(lo, hi))
        sky = report.get("settings", {}).get("sky", [0.0, 0.0, 0.0])
        world = bpy.data.worlds.new("bake sky")
        world.use_nodes = True
        bg = world.node_tree.nodes["Background"]
        bg.inputs["Color"].default_value = (sky[0], sky[1], sky[2], 1.0)
        bg.inputs["Strength"].default_value = 1.0
        scene.world = world
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = opts["samples"]
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 0
        scene.cycles.transparent_max_bounces = 64
        scene.cycles.pixel_filter_type = "BOX"
        scene.cycles.filter_width = 1.0
        scene.view_settings.view_transform = "Standard"
        scene.view_settings.look = "None"
        scene.view_settings.exposure = math.log2(preview["exposure"])
        scene.view_settings.gamma = 1.0
        scene.display_settings.display_device = "sRGB"
        scene.render.image_settings.file_format = "PNG"
        scene.render.image_settings.color_mode = "RGB"
        scene.render.image_settings.color_depth = "8"
        scene.render.filepath = os.path.abspath(opts["render"])
        bpy.ops.render.render(write_still=True)
        print(f"blender_preview: rendered {scene.render.filepath}")
    if opts["save"]:
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(opts["save"]))
        print(f"blender_preview: saved {opts['save']}")


if __name__ == "__main__":
    main()
