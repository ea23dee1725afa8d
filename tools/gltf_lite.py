"""A small glTF 2.0 reader for the tools: world-space triangles per node primitive, with their
attributes, materials as `bake` reads them, and punctual lights. numpy only.

Reads .gltf (external or data: buffers) and .glb; dense and sparse accessors, normalized integers,
node TRS and matrices, triangle lists, strips and fans.
"""
import base64
import json
import math
import os
import struct
import urllib.parse

import numpy as np

COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def read_document(path):
    """(json document, list of buffer bytes)."""
    with open(path, "rb") as f:
        raw = f.read()
    bin_chunk = None
    if raw[:4] == b"glTF":
        (json_len,) = struct.unpack_from("<I", raw, 12)
        doc = json.loads(raw[20 : 20 + json_len])
        rest = 20 + json_len
        if rest + 8 <= len(raw):
            (bin_len,) = struct.unpack_from("<I", raw, rest)
            bin_chunk = raw[rest + 8 : rest + 8 + bin_len]
    else:
        doc = json.loads(raw)
    base = os.path.dirname(os.path.abspath(path))
    buffers = []
    for i, b in enumerate(doc.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            buffers.append(bin_chunk if i == 0 else b"")
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            with open(os.path.join(base, urllib.parse.unquote(uri)), "rb") as f:
                buffers.append(f.read())
    return doc, buffers


def accessor(doc, buffers, index):
    acc = doc["accessors"][index]
    n, comps = acc["count"], COMPONENTS[acc["type"]]
    dtype = DTYPES[acc["componentType"]]
    if "bufferView" in acc:
        view = doc["bufferViews"][acc["bufferView"]]
        data = buffers[view.get("buffer", 0)]
        offset = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        item = np.dtype(dtype).itemsize * comps
        stride = view.get("byteStride", item)
        raw = np.frombuffer(data, dtype=np.uint8, count=stride * (n - 1) + item if n else 0, offset=offset)
        if n:
            rows = np.lib.stride_tricks.as_strided(raw, shape=(n, item), strides=(stride, 1))
            out = np.ascontiguousarray(rows).view(dtype).reshape(n, comps).astype(np.float64)
        else:
            out = np.zeros((0, comps))
    else:
        out = np.zeros((n, comps))
    sparse = acc.get("sparse")
    if sparse:
        c = sparse["count"]
        iv = doc["bufferViews"][sparse["indices"]["bufferView"]]
        idx = np.frombuffer(
            buffers[iv.get("buffer", 0)], dtype=DTYPES[sparse["indices"]["componentType"]], count=c,
            offset=iv.get("byteOffset", 0) + sparse["indices"].get("byteOffset", 0))
        vv = doc["bufferViews"][sparse["values"]["bufferView"]]
        vals = np.frombuffer(
            buffers[vv.get("buffer", 0)], dtype=dtype, count=c * comps,
            offset=vv.get("byteOffset", 0) + sparse["values"].get("byteOffset", 0)).reshape(c, comps)
        out[idx.astype(np.int64)] = vals
    if acc.get("normalized") and acc["componentType"] in NORM:
        out = np.maximum(out / NORM[acc["componentType"]], -1.0)
    return out


def node_matrix(node):
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    t = node.get("translation", [0, 0, 0])
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    s = node.get("scale", [1, 1, 1])
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r * np.array(s)[None, :]
    m[:3, 3] = t
    return m


def triangle_list(mode, idx):
    if mode == 4:
        return idx.reshape(-1, 3)
    if mode == 5:
        tris = [(idx[i], idx[i + 1], idx[i + 2]) if i % 2 == 0 else (idx[i + 1], idx[i], idx[i + 2]) for i in range(len(idx) - 2)]
        return np.array(tris, dtype=np.int64).reshape(-1, 3)
    if mode == 6:
        return np.array([(idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1)], dtype=np.int64).reshape(-1, 3)
    return np.zeros((0, 3), dtype=np.int64)


class Primitive:
    """One node primitive in world space."""

    def __init__(self, node, mesh, prim, material, positions, triangles, texcoords, mirrored):
        self.node, self.mesh, self.primitive, self.material = node, mesh, prim, material
        self.positions = positions  # (V, 3) world space
        self.triangles = triangles  # (T, 3) front faces counter-clockwise (mirroring undone)
        self.texcoords = texcoords  # list of (V, 2)
        self.mirrored = mirrored

    def face_normals(self):
        a, b, c = (self.positions[self.triangles[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.where(length > 0, n / np.maximum(length, 1e-300), 0.0), 0.5 * length[:, 0]


def load(path):
    """(document, primitives, lights) of the default scene."""
    doc, buffers = read_document(path)
    prims, lights = [], []
    scene = doc.get("scenes", [{}])[doc.get("scene", 0)] if doc.get("scenes") else {"nodes": []}
    stack = [(n, np.eye(4)) for n in reversed(scene.get("nodes", []))]
    while stack:
        ni, parent = stack.pop()
        node = doc["nodes"][ni]
        world = parent @ node_matrix(node)
        mirrored = np.linalg.det(world[:3, :3]) < 0
        light = node.get("extensions", {}).get("KHR_lights_punctual")
        if light is not None:
            spec = doc["extensions"]["KHR_lights_punctual"]["lights"][light["light"]]
            lights.append({"spec": spec, "position": world[:3, 3].copy(),
                           "direction": -world[:3, 2] / max(np.linalg.norm(world[:3, 2]), 1e-300)})
        if "mesh" in node:
            for pi, p in enumerate(doc["meshes"][node["mesh"]]["primitives"]):
                mode = p.get("mode", 4)
                if mode not in (4, 5, 6):
                    continue
                pos = accessor(doc, buffers, p["attributes"]["POSITION"])
                pos = (np.c_[pos, np.ones(len(pos))] @ world.T)[:, :3]
                idx = accessor(doc, buffers, p["indices"])[:, 0].astype(np.int64) if "indices" in p else np.arange(len(pos))
                tris = triangle_list(mode, idx)
                if mirrored:
                    tris = tris[:, [0, 2, 1]]
                tcs = []
                k = 0
                while f"TEXCOORD_{k}" in p["attributes"]:
                    tcs.append(accessor(doc, buffers, p["attributes"][f"TEXCOORD_{k}"]))
                    k += 1
                prims.append(Primitive(ni, node["mesh"], pi, p.get("material"), pos, tris, tcs, mirrored))
        stack.extend((c, world) for c in reversed(node.get("children", [])))
    return doc, prims, lights


def material_model(doc, index):
    """What `bake` reads of a material: diffuse reflectance, emitted radiance, textures, sidedness."""
    m = doc["materials"][index] if index is not None else {}
    pbr = m.get("pbrMetallicRoughness", {})
    base = np.array(pbr.get("baseColorFactor", [1, 1, 1, 1])[:3], dtype=np.float64)
    metallic = float(pbr.get("metallicFactor", 1.0))
    albedo = np.clip(base * (1.0 - metallic), 0.0, 1.0)
    strength = m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    emission = np.array(m.get("emissiveFactor", [0, 0, 0]), dtype=np.float64) * strength
    return {
        "albedo": albedo,
        "emission": emission,
        "albedo_texture": "baseColorTexture" in pbr and metallic < 1.0,
        "emission_texture": "emissiveTexture" in m and emission.max() > 0,
        "double_sided": bool(m.get("doubleSided", False)),
        "alpha": m.get("alphaMode", "OPAQUE"),
        "lightmap": m.get("extensions", {}).get("MOZ_lightmap"),
        "name": m.get("name") or ("default" if index is None else f"material {index}"),
    }


def bounds(prims):
    pts = np.concatenate([p.positions[p.triangles.reshape(-1)] for p in prims if len(p.triangles)])
    return pts.min(axis=0), pts.max(axis=0)


def spot_cones(spec):
    s = spec.get("spot", {})
    return float(s.get("innerConeAngle", 0.0)), float(s.get("outerConeAngle", math.pi / 4))
