#!/usr/bin/env python3
"""Writes the hard rooms of the bench as glTF 2.0 (OUT.gltf with its .bin beside it).

    python3 tools/make_room.py OUT.gltf smooth [--flat] [--drop D]
    python3 tools/make_room.py OUT.gltf flush
    python3 tools/make_room.py OUT.gltf panel [--gap G]
    python3 tools/make_room.py OUT.gltf chapel
    python3 tools/make_room.py OUT.gltf house
    python3 tools/make_room.py OUT.gltf shed

smooth: a 4 × 3 × 4 m box room (metres), open on its +z side, seen from inside, its walls, floor and
    ceiling one quad each that share their corner vertices with smoothed normals: Blender's "shade
    smooth" on a box, whose normals lean up to 55° off the faces at the corners. Lit by a thin
    (5 cm) emissive slab of 1 × 1 m flush against the ceiling. `--flat` gives every face its own
    vertices and face normals (the same room shaded flat); `--drop D` hangs the slab D metres lower.
flush: the same room flat-shaded and closed except for a 1 × 1 m opening in its +z wall, lit by
    the ceiling slab and by a glowing 1.2 × 0.6 m panel pressed 2 cm into the -x wall (its front
    1 cm proud of the wall, its back and sides inside it): emitters touching surfaces.
panel: the smooth room's box, flat-shaded, lit only by a glowing 1.2 × 0.6 × 0.02 m panel whose back
    lies on the -x wall; `--gap G` moves it G metres off the wall (a negative G presses it in).
chapel: a closed 8 × 6 × 16 m nave lit only by its windows: five 1.5 × 3 m panes of emissive,
    blended (alphaMode BLEND, alpha 0.35), half transmitting (KHR_materials_transmission 0.5),
    double-sided glass set into the side walls, and a row
    of pillars. Bake it with the default sky (none): light comes from within; the building's own
    camera stands outside, so the preview's camera is the bake's to choose.
house: a 6 × 3 × 8 m house with walls 0.2 m thick, its door open, on a 16 × 17 m ground, lit by a ceiling
    slab inside: a building lit from within (bake it under a little sky, --sky 0.05).
shed: a closed 4 × 3 × 8 m shed of 0.1 m walls and roof standing on a 12 × 12 m ground that is one
    quad running under its walls (bake it under --sky 1): inside it is dark, outside the sky lights
    the ground, and the ground's lightmap holds both sides of each wall in neighbouring texels.

Every scene carries no camera; materials are plain (base colour factors, no textures).
Deterministic: the same arguments give the same bytes.
"""
import json
import math
import struct
import sys


class Mesh:
    """Triangles of one material each, written as one glTF mesh with a primitive per material."""

    def __init__(self):
        self.prims = {}  # material -> (positions, normals, indices)

    def quad(self, mat, a, b, c, d):
        """A quad a-b-c-d counter-clockwise from its front, with its own four vertices."""
        n = normal(a, b, d)
        p, nn, i = self.prims.setdefault(mat, ([], [], []))
        base = len(p)
        p.extend([a, b, c, d])
        nn.extend([n] * 4)
        i.extend([base, base + 1, base + 2, base, base + 2, base + 3])

    def box(self, mat, lo, hi):
        """An outward axis-aligned box."""
        x0, y0, z0 = lo
        x1, y1, z1 = hi
        self.quad(mat, (x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0))
        self.quad(mat, (x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1))
        self.quad(mat, (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1))
        self.quad(mat, (x1, y0, z0), (x0, y0, z0), (x0, y1, z0), (x1, y1, z0))
        self.quad(mat, (x1, y0, z1), (x1, y0, z0), (x1, y1, z0), (x1, y1, z1))
        self.quad(mat, (x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0))

    def smooth(self, mat, quads):
        """Quads that share vertices at equal positions, each vertex's normal the normalized sum of
        its faces' normals: a mesh shaded smooth."""
        p, nn, i = self.prims.setdefault(mat, ([], [], []))
        base, index, verts, sums = len(p), {}, [], []
        for q in quads:
            n = normal(q[0], q[1], q[3])
            ids = []
            for v in q:
                key = tuple(round(c, 6) for c in v)
                if key not in index:
                    index[key] = len(verts)
                    verts.append(v)
                    sums.append([0.0, 0.0, 0.0])
                k = index[key]
                sums[k] = [s + c for s, c in zip(sums[k], n)]
                ids.append(base + k)
            i.extend([ids[0], ids[1], ids[2], ids[0], ids[2], ids[3]])
        p.extend(verts)
        nn.extend(unit(s) for s in sums)


def unit(v):
    ln = math.sqrt(sum(c * c for c in v)) or 1.0
    return [c / ln for c in v]


def normal(a, b, d):
    u = [b[k] - a[k] for k in range(3)]
    v = [d[k] - a[k] for k in range(3)]
    return unit([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


def room_quads(w, h, d, open_front):
    """A w × h × d box room's inward faces (x 0..w, y 0..h, z 0..d), without its +z wall if
    `open_front`."""
    q = [
        ((0, 0, 0), (0, 0, d), (w, 0, d), (w, 0, 0)),  # floor, facing up
        ((0, h, 0), (w, h, 0), (w, h, d), (0, h, d)),  # ceiling, facing down
        ((0, 0, 0), (w, 0, 0), (w, h, 0), (0, h, 0)),  # back wall z = 0, facing +z
        ((0, 0, d), (0, 0, 0), (0, h, 0), (0, h, d)),  # x = 0, facing +x
        ((w, 0, 0), (w, 0, d), (w, h, d), (w, h, 0)),  # x = w, facing -x
    ]
    if not open_front:
        q.append(((w, 0, d), (0, 0, d), (0, h, d), (w, h, d)))  # z = d, facing -z
    return q


def smooth_room(args):
    mesh = Mesh()
    flat = "--flat" in args
    drop = float(args[args.index("--drop") + 1]) if "--drop" in args else 0.0
    quads = room_quads(4.0, 3.0, 4.0, True)
    if flat:
        for q in quads:
            mesh.quad(0, *q)
    else:
        mesh.smooth(0, quads)
    top = 3.0 - drop
    mesh.box(1, (1.5, top - 0.05, 1.5), (2.5, top, 2.5))
    mats = [room_material("room"), lamp("slab", 8.0)]
    return mesh, mats


def flush_room(_args):
    mesh = Mesh()
    w, h, d = 4.0, 3.0, 4.0
    for q in room_quads(w, h, d, True):
        mesh.quad(0, *q)
    # The +z wall with a 1 × 1 m opening in its middle (x 1.5..2.5, y 1..2): four quads around it.
    for x0, x1, y0, y1 in ((0, w, 0, 1), (0, w, 2, h), (0, 1.5, 1, 2), (2.5, w, 1, 2)):
        mesh.quad(0, (x1, y0, d), (x0, y0, d), (x0, y1, d), (x1, y1, d))
    mesh.box(1, (1.5, h - 0.05, 1.5), (2.5, h, 2.5))
    # The panel: 2 cm deep, 1 cm of it inside the x = 0 wall.
    mesh.box(2, (-0.01, 1.0, 1.4), (0.01, 1.6, 2.6))
    mats = [room_material("room"), lamp("slab", 8.0), lamp("panel", 4.0)]
    return mesh, mats


def panel_room(args):
    mesh = Mesh()
    gap = float(args[args.index("--gap") + 1]) if "--gap" in args else 0.0
    for q in room_quads(4.0, 3.0, 4.0, True):
        mesh.quad(0, *q)
    mesh.box(1, (gap, 1.0, 1.4), (gap + 0.02, 1.6, 2.6))
    return mesh, [room_material("room"), lamp("panel", 4.0)]


def chapel(_args):
    mesh = Mesh()
    w, h, d = 8.0, 6.0, 16.0
    stone = 0
    for q in room_quads(w, h, d, False):
        (a, b, c, e) = q
        if a[0] == b[0] == c[0] == e[0] and a[0] in (0.0, w):
            # A side wall: window openings 1.5 m wide, 2 to 5 m up, every 3 m along z.
            x = a[0]
            zs = [1.25 + 3 * k for k in range(5)]
            cuts = [0.0] + [z for z0 in zs for z in (z0, z0 + 1.5)] + [d]
            for k in range(len(cuts) - 1):
                z0, z1 = cuts[k], cuts[k + 1]
                spans = [(0.0, h)] if k % 2 == 0 else [(0.0, 2.0), (5.0, h)]
                for y0, y1 in spans:
                    if x == 0.0:
                        mesh.quad(stone, (0, y0, z1), (0, y0, z0), (0, y1, z0), (0, y1, z1))
                    else:
                        mesh.quad(stone, (w, y0, z0), (w, y0, z1), (w, y1, z1), (w, y1, z0))
            for z0 in zs:
                if x == 0.0:
                    mesh.quad(1, (0, 2, z0 + 1.5), (0, 2, z0), (0, 5, z0), (0, 5, z0 + 1.5))
                else:
                    mesh.quad(1, (w, 2, z0), (w, 2, z0 + 1.5), (w, 5, z0 + 1.5), (w, 5, z0))
        else:
            mesh.quad(stone, *q)
    for z in (3.5, 6.5, 9.5, 12.5):
        for x in (2.5, 5.5):
            mesh.box(stone, (x - 0.25, 0.0, z - 0.25), (x + 0.25, h, z + 0.25))
    glass = lamp("glass", 3.0)
    glass.update({"alphaMode": "BLEND", "doubleSided": True})
    glass["extensions"]["KHR_materials_transmission"] = {"transmissionFactor": 0.5}
    glass["pbrMetallicRoughness"]["baseColorFactor"] = [0.8, 0.85, 1.0, 0.35]
    mats = [room_material("stone"), glass]
    return mesh, mats


def house(_args):
    """A 6 × 3 × 8 m house with 0.2 m walls, seen from both sides, its door open (1 × 2 m in its +z
    wall), on a 16 × 17 m ground, lit by a ceiling slab inside."""
    mesh = Mesh()
    w, h, d, t = 6.0, 3.0, 8.0, 0.2
    for q in room_quads(w, h, d, True):
        mesh.quad(0, *q)
    door = (2.5, 3.5, 0.0, 2.0)
    # The +z wall inside (facing -z) and outside (facing +z) around the door, and the jambs.
    for x0, x1, y0, y1 in ((0, door[0], 0, h), (door[1], w, 0, h), (door[0], door[1], door[3], h)):
        mesh.quad(0, (x1, y0, d), (x0, y0, d), (x0, y1, d), (x1, y1, d))
        mesh.quad(0, (x0, y0, d + t), (x1, y0, d + t), (x1, y1, d + t), (x0, y1, d + t))
    mesh.quad(0, (door[0], 0, d), (door[0], 0, d + t), (door[0], 2, d + t), (door[0], 2, d))
    mesh.quad(0, (door[1], 0, d + t), (door[1], 0, d), (door[1], 2, d), (door[1], 2, d + t))
    mesh.quad(0, (door[0], 2, d), (door[0], 2, d + t), (door[1], 2, d + t), (door[1], 2, d))
    # The outside of the other walls and the roof, facing out.
    mesh.quad(0, (-t, 0, d + t), (-t, 0, -t), (-t, h + t, -t), (-t, h + t, d + t))  # -x
    mesh.quad(0, (w + t, 0, -t), (w + t, 0, d + t), (w + t, h + t, d + t), (w + t, h + t, -t))  # +x
    mesh.quad(0, (w + t, 0, -t), (-t, 0, -t), (-t, h + t, -t), (w + t, h + t, -t))  # -z
    mesh.quad(0, (-t, h + t, -t), (-t, h + t, d + t), (w + t, h + t, d + t), (w + t, h + t, -t))  # roof
    for x0, x1 in ((-t, 0.0), (w, w + t)):  # the front wall's ends, outside
        mesh.quad(0, (x0, 0, d + t), (x1, 0, d + t), (x1, h + t, d + t), (x0, h + t, d + t))
    mesh.quad(0, (0, h, d + t), (w, h, d + t), (w, h + t, d + t), (0, h + t, d + t))
    mesh.quad(2, (-5, 0, -3), (-5, 0, 14), (11, 0, 14), (11, 0, -3))  # ground
    mesh.box(1, (2.5, h - 0.05, 3.5), (3.5, h, 4.5))
    return mesh, [room_material("wall"), lamp("slab", 8.0), room_material("ground")]


def shed(_args):
    mesh = Mesh()
    mesh.quad(0, (0, 0, 0), (0, 0, 12), (12, 0, 12), (12, 0, 0))  # ground, one quad
    t, h = 0.1, 3.0
    mesh.box(1, (2, 0, 2), (2 + t, h, 10 + t))  # -x wall
    mesh.box(1, (6, 0, 2), (6 + t, h, 10 + t))  # +x wall
    mesh.box(1, (2 + t, 0, 2), (6, h, 2 + t))  # -z wall
    mesh.box(1, (2 + t, 0, 10), (6, h, 10 + t))  # +z wall
    mesh.box(1, (2, h, 2), (6 + t, h + t, 10 + t))  # roof
    return mesh, [room_material("ground"), room_material("wall")]


def room_material(name):
    return {"name": name, "pbrMetallicRoughness": {"baseColorFactor": [0.7, 0.7, 0.7, 1.0], "metallicFactor": 0.0}}


def lamp(name, strength):
    return {
        "name": name,
        "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0},
        "emissiveFactor": [1.0, 0.95, 0.85],
        "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": strength}},
    }


def write(out, mesh, mats):
    blob = bytearray()
    views, accessors, prims = [], [], []

    def add(data, fmt, kind, comp, target, minmax=None):
        while len(blob) % 4:
            blob.append(0)
        off = len(blob)
        blob.extend(struct.pack("<" + fmt * len(data), *data))
        views.append({"buffer": 0, "byteOffset": off, "byteLength": len(blob) - off, "target": target})
        width = {"VEC3": 3, "SCALAR": 1}[kind]
        acc = {"bufferView": len(views) - 1, "componentType": comp, "count": len(data) // width, "type": kind}
        if minmax:
            acc["min"], acc["max"] = minmax
        accessors.append(acc)
        return len(accessors) - 1

    for mat in sorted(mesh.prims):
        p, n, i = mesh.prims[mat]
        lo = [min(v[k] for v in p) for k in range(3)]
        hi = [max(v[k] for v in p) for k in range(3)]
        pa = add([float(c) for v in p for c in v], "f", "VEC3", 5126, 34962, (lo, hi))
        na = add([c for v in n for c in v], "f", "VEC3", 5126, 34962)
        ia = add(i, "I", "SCALAR", 5125, 34963)
        prims.append({"attributes": {"POSITION": pa, "NORMAL": na}, "indices": ia, "material": mat})
    name = out.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    doc = {
        "asset": {"version": "2.0", "generator": "bake tools/make_room.py"},
        "extensionsUsed": sorted({x for m in mats for x in m.get("extensions", {})}),
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": name, "primitives": prims}],
        "materials": mats,
        "buffers": [{"uri": name + ".bin", "byteLength": len(blob)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    with open(out, "w") as f:
        json.dump(doc, f)
    folder = out.rsplit("/", 1)[0] + "/" if "/" in out else ""
    with open(folder + name + ".bin", "wb") as f:
        f.write(blob)
    tris = sum(len(v[2]) for v in mesh.prims.values()) // 3
    print(f"{out}: {tris} triangles, {len(mats)} materials")


def main():
    args = sys.argv[1:]
    kinds = {"smooth": smooth_room, "flush": flush_room, "panel": panel_room, "chapel": chapel, "house": house, "shed": shed}
    if len(args) < 2 or args[1] not in kinds:
        sys.exit(__doc__)
    mesh, mats = kinds[args[1]](args[2:])
    write(args[0], mesh, mats)


if __name__ == "__main__":
    main()
