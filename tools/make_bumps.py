#!/usr/bin/env python3
"""Writes a small normal-mapped room as glTF 2.0 (OUT.gltf, its .bin and normal map PNG beside it).

    python3 tools/make_bumps.py OUT.gltf

A 4 × 4 m floor and a 4 × 2.5 m back wall (metres), both of a grey material whose normalTexture
is a field of smooth round bumps (tangent-space normals, +Y up as glTF says), lit by a square emissive
panel low on the left wall, so light grazes the bumps; and a camera looking at the wall. The
scene for directional lightmaps (`bake --directional`): without the direction map the bumps
cannot catch the light. Deterministic, no dependencies beyond the standard library.
"""
import base64
import json
import math
import struct
import sys
import zlib

SIZE = 128  # normal map pixels
BUMPS = 8  # bumps across the texture


def png(width, height, rows):
    """An 8-bit RGB PNG from rows of bytes."""

    def chunk(kind, data):
        c = struct.pack(">I", len(data)) + kind + data
        return c + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + bytes(r) for r in rows)
    head = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def normal_map():
    """Round bumps, smooth everywhere (a height field of raised cosines, one per cell, its slope
    at most about 50°): tangent-space normals encoded (n + 1) / 2."""
    rows = []
    cell = SIZE / BUMPS
    k = 1.2  # slope scale
    for y in range(SIZE):
        row = []
        for x in range(SIZE):
            # Image rows go down; the normal map's +Y is up, so the slope along v is negated.
            ax = 2 * math.pi * ((x + 0.5) % cell) / cell
            ay = 2 * math.pi * ((y + 0.5) % cell) / cell
            # h = (1 - cos ax)(1 - cos ay) / 4; its gradient, per unit of the cell's phase
            dx = math.sin(ax) * (1 - math.cos(ay)) / 4
            dy = -(1 - math.cos(ax)) * math.sin(ay) / 4
            n = (-k * dx, -k * dy, 1.0)
            ln = math.sqrt(sum(c * c for c in n))
            row.extend(round((c / ln + 1) / 2 * 255) for c in n)
        rows.append(row)
    return png(SIZE, SIZE, rows)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    out = sys.argv[1]
    stem = out[:-5] if out.endswith(".gltf") else out
    name = stem.replace("\\", "/").split("/")[-1]
    bin_data = bytearray()
    views, accessors, meshes, nodes = [], [], [], []

    def add(data, target, count, kind, lo=None, hi=None):
        while len(bin_data) % 4:
            bin_data.append(0)
        views.append({"buffer": 0, "byteOffset": len(bin_data), "byteLength": len(data), "target": target})
        bin_data.extend(data)
        a = {"bufferView": len(views) - 1, "componentType": 5126 if kind != "SCALAR" else 5125, "count": count,
             "type": kind}
        if lo is not None:
            a["min"], a["max"] = lo, hi
        accessors.append(a)
        return len(accessors) - 1

    def quad(corners, uv_scale, material, cells=8):
        """A quad split into cells × cells (corners counter-clockwise from the front)."""
        a, b, _, d = corners
        u = [b[k] - a[k] for k in range(3)]
        v = [d[k] - a[k] for k in range(3)]
        n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        ln = math.sqrt(sum(c * c for c in n))
        n = [c / ln for c in n]
        pos, nor, uvs, idx = [], [], [], []
        for j in range(cells + 1):
            for i in range(cells + 1):
                s, t = i / cells, j / cells
                pos.append([a[k] + u[k] * s + v[k] * t for k in range(3)])
                nor.append(n)
                # Texture v grows downward in the image: along the quad's second edge, v falls.
                uvs.append([s * uv_scale[0], (1 - t) * uv_scale[1]])
        for j in range(cells):
            for i in range(cells):
                p = j * (cells + 1) + i
                idx.extend([p, p + 1, p + cells + 2, p, p + cells + 2, p + cells + 1])
        flat = lambda rows: b"".join(struct.pack("<%df" % len(r), *r) for r in rows)
        lo = [min(p[k] for p in pos) for k in range(3)]
        hi = [max(p[k] for p in pos) for k in range(3)]
        attrs = {"POSITION": add(flat(pos), 34962, len(pos), "VEC3", lo, hi),
                 "NORMAL": add(flat(nor), 34962, len(nor), "VEC3"),
                 "TEXCOORD_0": add(flat(uvs), 34962, len(uvs), "VEC2")}
        ind = add(struct.pack("<%dI" % len(idx), *idx), 34963, len(idx), "SCALAR")
        meshes.append({"primitives": [{"attributes": attrs, "indices": ind, "material": material}]})
        nodes.append({"mesh": len(meshes) - 1})

    w, h = 2.0, 2.5
    quad([[-w, 0, w], [w, 0, w], [w, 0, -w], [-w, 0, -w]], (2, 2), 0)  # floor, +Y
    quad([[-w, 0, -w], [w, 0, -w], [w, h, -w], [-w, h, -w]], (2, 1.25), 0)  # back wall, +Z
    p = 0.25
    x, z = -w + 0.01, -w + 1.0
    quad([[x, 0.2, z], [x, 0.2 + 2 * p, z], [x, 0.2 + 2 * p, z + 2 * p], [x, 0.2, z + 2 * p]], (1, 1), 1,
         cells=1)  # panel on the left, facing +X
    pitch = math.radians(-20)
    nodes.append({"camera": 0, "translation": [0.3, 1.4, 1.9],
                  "rotation": [math.sin(pitch / 2), 0, 0, math.cos(pitch / 2)]})
    doc = {
        "asset": {"version": "2.0", "generator": "bake tools/make_bumps.py"},
        "scene": 0,
        "scenes": [{"nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": meshes,
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.9, "aspectRatio": 1.5, "znear": 0.05}}],
        "materials": [
            {"name": "bumps", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1], "metallicFactor": 0},
             "normalTexture": {"index": 0}},
            {"name": "panel", "pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0, 1], "metallicFactor": 0},
             "emissiveFactor": [1, 0.9, 0.8], "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 40}}},
        ],
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
        "images": [{"uri": "data:image/png;base64," + base64.b64encode(normal_map()).decode()}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(bin_data), "uri": name + ".bin"}],
    }
    with open(stem + ".bin", "wb") as f:
        f.write(bin_data)
    with open(stem + ".gltf", "w") as f:
        json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
