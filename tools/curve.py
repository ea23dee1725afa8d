"""What accuracy costs in time: sweeps bake's quality knobs on three scenes, measures each bake's
wall time, rays and peak memory, and its error against the Mitsuba reference (tools/reference.py),
then writes a CSV, a log-log plot and a Markdown table.

    tools/.venv-ref/bin/python tools/curve.py [--out tools/curve] [--quick] [--cycles | --cycles-from CSV]
                                              [--scenes cornell,yard,lamps] [--knobs hemicube,interpolate,...]
    tools/.venv-ref/bin/python tools/curve.py --scenes pandora     # the shared level: level_accuracy_time.*
    tools/.venv-ref/bin/python tools/curve.py --scenes pandora --point "--texel-budget 1048576"   # one bake, printed

`--point FLAGS` bakes each scene once with FLAGS (the scene's own, such as pandora's sky, added) and
prints its time, rays and error, writing nothing: the quick check of one candidate against the
reference a committed curve was measured with.

Scenes: the Cornell box fixture (an emissive ceiling light, open front), an open yard under a
uniform sky (ground and blocks) and a closed room lit only by four small, bright emissive tiles.
Each knob (texel budget, hemicube resolution, patch size, solver tolerance, hemicube
interpolation, emitter sampling) is swept with the others at the medium preset, the texel budget
once more at hemicube 24 ("texel-budget@hemicube24"), the hemicube once more without emitter
sampling ("hemicube@emitters-off"), and every preset is baked as it is. `--scenes pandora` measures
the shared level under `--sky 1,1,1` instead: every preset, and the hemicube and the
interpolation threshold swept at production density (`--texel-budget 1048576`), into
level_accuracy_time.csv, .md and .png.

Error: at fixed probe points, spread over all surfaces by area (the same points for every bake),
the lightmap value a viewer reads (bilinear, at the probe's lightmap UV) against the reference
irradiance there: mean |bake − reference| / mean reference, over luminance. Probes that the
reference finds unlit (under 1 % of the mean: inside or under geometry) are left out and counted.
The reference's own noise is printed; errors near it are not resolved.

--cycles adds Blender Cycles bakes of the same scenes at the same lightmap resolution (DIFFUSE pass,
DIRECT + INDIRECT, no COLOR, × π; adaptive sampling off) at increasing sample counts, with Blender 5
(tools/.venv-bpy); its time is the bake operator's alone (Blender's start and import excluded).
--cycles-samples sets the sample counts (default 16,64,256,1024,2048).
--cycles-from takes those rows from an earlier run's CSV instead (Cycles does not change when bake
does).
"""
import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import gltf_lite  # noqa: E402
import reference  # noqa: E402

PRESETS = ["draft", "medium", "high", "ultra"]
MEDIUM = {"texel-budget": 16384, "hemicube": 16, "patch-size": 4, "tolerance": 1e-4, "interpolate": 0.1,
          "emitter-sampling": "auto"}
SWEEPS = {
    "texel-budget": [2048, 4096, 16384, 32768, 65536],
    "hemicube": [8, 16, 24, 48],
    "patch-size": [1, 2, 4, 8],
    "tolerance": [1e-2, 1e-3, 1e-4, 1e-5],
    "interpolate": [0, 0.03, 0.1, 0.3, 1.0],
    "emitter-sampling": ["auto", "off"],
}
# Knobs swept around another setting than medium: the texel budget at hemicube 24 (where high and
# ultra sit) and the hemicube without emitter sampling (what sampling buys at each resolution).
EXTRA_SWEEPS = {"texel-budget@hemicube24": ({"hemicube": 24}, "texel-budget", [2048, 8192, 16384, 32768, 65536]),
                "hemicube@emitters-off": ({"emitter-sampling": "off"}, "hemicube", [16, 24, 48, 96])}
# Samples per probe × this: the yard's sky is sampled over the whole sphere and needs more.
SPP_FACTOR = {"cornell": 1, "yard": 8, "lamps": 1, "pandora": 1}
# The shared level (pandora, under a uniform sky): the default preset, and knobs swept around the
# production density (--texel-budget 1048576: 1.25 M texels, 3.9 texels per metre) with what a
# level casts by default (hemicube 12, spread 0.25 on cells of 4, the refinement at hemicube 10: five
# sixths of the hemicube, as a level's default; the knobs are given explicitly).
LEVEL = os.path.join(os.path.dirname(REPO), "shared", "scenes", "calinou_pandora", "pandora.gltf")
LEVEL_BASE = {"texel-budget": 1048576, "hemicube": 12, "interpolate": 0.25, "interpolate-stride": 4}
LEVEL_SWEEPS = {"hemicube": [8, 12, 16], "interpolate": [0.1, 0.25, 0.5, 1.0], "refine-hemicube": [8, 10, 12]}
QUICK_SWEEPS = {"texel-budget": [1024, 4096], "hemicube": [8, 16], "patch-size": [2], "tolerance": [1e-2],
                "interpolate": [0.3], "emitter-sampling": ["off"]}


# ---------------------------------------------------------------- generated scenes

class Doc:
    """A tiny glTF writer: quads and boxes, one node per part, materials by factor."""

    def __init__(self):
        self.pos, self.idx, self.parts, self.materials = [], [], [], []

    def material(self, albedo, emission=0.0):
        m = {"pbrMetallicRoughness": {"baseColorFactor": list(albedo) + [1.0], "metallicFactor": 0.0},
             "name": f"m{len(self.materials)}"}
        if emission > 0:
            m["emissiveFactor"] = [1.0, 1.0, 1.0]
            m["extensions"] = {"KHR_materials_emissive_strength": {"emissiveStrength": emission}}
        self.materials.append(m)
        return len(self.materials) - 1

    def quads(self, quads, material):
        p, i = [], []
        for q in quads:
            b = len(p)
            p += [list(map(float, c)) for c in q]
            i += [b, b + 1, b + 2, b, b + 2, b + 3]
        self.parts.append((np.array(p, np.float32), np.array(i, np.uint32), material))

    def box(self, lo, hi, material, inward=False, bottom=True):
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        faces = [
            [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],  # +z
            [(x1, y0, z0), (x0, y0, z0), (x0, y1, z0), (x1, y1, z0)],  # -z
            [(x1, y0, z1), (x1, y0, z0), (x1, y1, z0), (x1, y1, z1)],  # +x
            [(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)],  # -x
            [(x0, y1, z1), (x1, y1, z1), (x1, y1, z0), (x0, y1, z0)],  # +y
            [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],  # -y
        ]
        if not bottom:
            faces = faces[:-1]
        if inward:
            faces = [f[::-1] for f in faces]
        self.quads(faces, material)

    def write(self, path):
        import base64

        bin_, views, accs, meshes, nodes = b"", [], [], [], []
        for k, (p, i, m) in enumerate(self.parts):
            for arr, target, typ, ctype in ((p, 34962, "VEC3", 5126), (i, 34963, "SCALAR", 5125)):
                while len(bin_) % 4:
                    bin_ += b"\0"
                views.append({"buffer": 0, "byteOffset": len(bin_), "byteLength": arr.nbytes, "target": target})
                bin_ += arr.tobytes()
                a = {"bufferView": len(views) - 1, "componentType": ctype, "count": int(arr.shape[0]), "type": typ}
                if typ == "VEC3":
                    a["min"], a["max"] = p.min(axis=0).tolist(), p.max(axis=0).tolist()
                accs.append(a)
            meshes.append({"primitives": [{"attributes": {"POSITION": len(accs) - 2}, "indices": len(accs) - 1, "material": m}]})
            nodes.append({"mesh": k, "name": f"part{k}"})
        doc = {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_materials_emissive_strength"], "scene": 0,
               "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes, "meshes": meshes,
               "materials": self.materials, "accessors": accs, "bufferViews": views,
               "buffers": [{"byteLength": len(bin_), "uri": "data:application/octet-stream;base64," + base64.b64encode(bin_).decode()}]}
        with open(path, "w") as f:
            json.dump(doc, f)
        return path


def yard(path):
    # The blocks stand on the ground without bottom faces, as a level's blocks would: a bottom face
    # lies on the ground plane back to back with it, where bake and the reference (one-sided
    # surfaces, ray origins off the surface along the normal) see the open sky below the ground
    # sheet and Cycles, whose rays start on the coplanar ground, sees black. Those 4 % of the probes
    # alone held Cycles' error at 6.3 % whatever its samples.
    d = Doc()
    ground, light_grey, red, blue = d.material((0.5, 0.5, 0.5)), d.material((0.8, 0.8, 0.8)), d.material((0.7, 0.2, 0.15)), d.material((0.2, 0.3, 0.7))
    d.quads([[(-6, 0, 6), (6, 0, 6), (6, 0, -6), (-6, 0, -6)]], ground)
    d.box((-3, 0, -2), (-1, 3, 0), light_grey, bottom=False)
    d.box((0.5, 0, -1), (1.5, 1, 0), red, bottom=False)
    d.box((1, 0, 1.5), (3.5, 0.5, 3), blue, bottom=False)
    d.box((-2, 0, 2), (-1.5, 4, 2.5), light_grey, bottom=False)
    return d.write(path)


def lamps(path):
    d = Doc()
    wall, floor, lamp = d.material((0.7, 0.7, 0.7)), d.material((0.5, 0.45, 0.4)), d.material((0.0, 0.0, 0.0), emission=400.0)
    d.box((-2, 0, -2), (2, 3, 2), wall, inward=True)
    d.box((-0.6, 0, -0.6), (0.6, 0.8, 0.6), floor)
    s = 0.06
    d.quads([[(x - s, 2.95, z - s), (x + s, 2.95, z - s), (x + s, 2.95, z + s), (x - s, 2.95, z + s)]
             for x, z in ((-1.2, -1.2), (1.2, -1.2), (-1.2, 1.2), (1.2, 1.2))], lamp)
    return d.write(path)


# ---------------------------------------------------------------- probes and errors

def probes(path, n, seed=1):
    """n points by area over every triangle: (key, triangle, barycentrics, point, normal)."""
    doc, prims, _ = gltf_lite.load(path)
    rows = []
    for pi, p in enumerate(prims):
        normals, areas = p.face_normals()
        for t in range(len(p.triangles)):
            if areas[t] > 0:
                rows.append((pi, t, areas[t], normals[t]))
    area = np.array([r[2] for r in rows])
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(rows), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    su = np.sqrt(u)
    bary = np.stack([1 - su, su * (1 - v), su * v], axis=1)
    out = []
    for k, j in enumerate(pick):
        pi, t, _, nrm = rows[j]
        prim = prims[pi]
        corners = prim.positions[prim.triangles[t]]
        out.append(((prim.node, prim.primitive), t, bary[k], bary[k] @ corners, nrm))
    return out


def bilinear(img, uv):
    h, w, _ = img.shape
    x, y = uv[0] * w - 0.5, uv[1] * h - 0.5
    x0, y0 = math.floor(x), math.floor(y)
    fx, fy = x - x0, y - y0
    at = lambda xi, yi: img[min(max(yi, 0), h - 1), min(max(xi, 0), w - 1)]  # noqa: E731
    return (at(x0, y0) * (1 - fx) + at(x0 + 1, y0) * fx) * (1 - fy) + (at(x0, y0 + 1) * (1 - fx) + at(x0 + 1, y0 + 1) * fx) * fy


def read_bake(gltf, probe_list, image_of=None):
    """The lightmap irradiance a viewer reads at each probe of a baked scene: bilinear, at the
    probe's lightmap UV, in the image `image_of(material index, MOZ_lightmap)` (default: the
    material's own lightmap × intensity)."""
    doc, prims, _ = gltf_lite.load(gltf)
    by_key = {(p.node, p.primitive): p for p in prims}
    base = os.path.dirname(gltf)
    image_of = image_of or (lambda material, moz: reference.read_lightmap(doc, moz, base))
    images = {}
    out = []
    for key, t, bary, point, _ in probe_list:
        p = by_key[key]
        moz = gltf_lite.material_model(doc, p.material)["lightmap"]
        if p.material not in images:
            images[p.material] = image_of(p.material, moz)
        # A primitive bake cut along its contacts has other triangles than the input's: the
        # probe's own point is found among them.
        t, bary = locate(p, t, bary, point)
        uv = bary @ p.texcoords[moz.get("texCoord", 1)][p.triangles[t]]
        out.append(bilinear(images[p.material], uv))
    return np.array(out)


def locate(prim, t, bary, point):
    """The triangle of `prim` holding `point` and its barycentrics there: triangle `t` at `bary`
    when that is still where the point lies (an uncut primitive), else the nearest triangle whose
    plane holds the point and whose corners enclose it."""
    if t < len(prim.triangles) and np.abs(bary @ prim.positions[prim.triangles[t]] - point).max() <= 1e-5 * (1 + np.abs(point).max()):
        return t, bary
    c = prim.positions[prim.triangles].astype(np.float64)
    e1, e2, d = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0], point - c[:, 0]
    n = np.cross(e1, e2)
    nn = (n * n).sum(1)
    ok = nn > 0
    dist = np.where(ok, np.abs((d * n).sum(1)) / np.sqrt(np.where(ok, nn, 1)), np.inf)
    w1 = np.where(ok, (np.cross(d, e2) * n).sum(1) / np.where(ok, nn, 1), -1)
    w2 = np.where(ok, (np.cross(e1, d) * n).sum(1) / np.where(ok, nn, 1), -1)
    inside = (w1 >= -1e-6) & (w2 >= -1e-6) & (w1 + w2 <= 1 + 1e-6)
    k = int(np.argmin(np.where(inside, dist, np.inf)))
    return k, np.array([1 - w1[k] - w2[k], w1[k], w2[k]])


def lum(c):
    return np.asarray(c) @ np.array([0.2126, 0.7152, 0.0722])


def error(bake_vals, ref, visible):
    b, r = lum(bake_vals)[visible], lum(ref)[visible]
    d = np.abs(b - r) / r.mean()
    return float(d.mean()), float(np.percentile(d, 95))


def reference_at(path, probe_list, spp, sky, cache):
    if os.path.exists(cache):
        z = np.load(cache)
        return z["mean"], z["err"], float(z["seconds"])
    import drjit as dr
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    ref = reference.Reference(mi, dr, *gltf_lite.load(path), sky)
    pts = np.array([p[3] for p in probe_list])
    nrm = np.array([p[4] for p in probe_list])
    t0 = time.time()
    mean, err = ref.at(pts, nrm, spp, 7)
    seconds = time.time() - t0
    np.savez(cache, mean=mean, err=err, seconds=seconds)
    return mean, err, seconds


# ---------------------------------------------------------------- bakes

def run_bake(binary, scene, out, flags):
    if os.path.exists(out):
        shutil.rmtree(out)
    cmd = [binary, scene, "--out", out, "--quiet", "--no-preview"] + flags
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"curve: {' '.join(cmd)} failed: {proc.stderr.decode()}")
    with open(os.path.join(out, "report.json")) as f:
        report = json.load(f)
    # The bake's own VmHWM: a child's ru_maxrss would start from this process's size at fork.
    return wall, report.get("peak_memory_mib"), report


def flags_for(knobs):
    return [x for k, v in knobs.items() for x in (f"--{k}", str(v))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(HERE, "curve"))
    ap.add_argument("--quick", action="store_true", help="two settings per knob, few probes (a smoke run)")
    ap.add_argument("--probes", type=int, default=1000)
    ap.add_argument("--spp", type=int, default=8192)
    ap.add_argument("--cycles", action="store_true", help="also bake with Blender Cycles")
    ap.add_argument("--cycles-samples", default="16,64,256,1024,2048", metavar="LIST",
                    help="the Cycles sample counts baked (comma-separated)")
    ap.add_argument("--scenes", default="cornell,yard,lamps")
    ap.add_argument("--binary", help="the bake executable (default: target/release/bake)")
    ap.add_argument("--point", metavar="FLAGS", help="bake each scene once with these flags and print the row")
    ap.add_argument("--knobs", help="comma-separated knobs to sweep (default: all, and the presets)")
    ap.add_argument("--cycles-from", metavar="CSV",
                    help="take the Cycles rows of an earlier run's CSV instead of baking with Blender again")
    args = ap.parse_args()
    if args.quick:
        args.probes, args.spp = min(args.probes, 300), min(args.spp, 256)
    binary = args.binary or os.path.join(REPO, "target", "release", "bake")
    if not os.path.exists(binary):
        sys.exit("curve: build first: cargo build --release")
    os.makedirs(args.out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="bake-curve-")
    cache_dir = os.path.join(REPO, "target", "curve-cache")
    os.makedirs(cache_dir, exist_ok=True)
    scenes = {
        "cornell": (os.path.join(REPO, "fixtures", "cornell_box", "CornellBox.glb"), [0.0, 0.0, 0.0], []),
        "yard": (yard(os.path.join(work, "yard.gltf")), [1.0, 1.0, 1.0], ["--sky", "1"]),
        "lamps": (lamps(os.path.join(work, "lamps.gltf")), [0.0, 0.0, 0.0], []),
        "pandora": (LEVEL, [1.0, 1.0, 1.0], ["--sky", "1,1,1"]),
    }
    sweeps = QUICK_SWEEPS if args.quick else SWEEPS
    rows = []
    for name in args.scenes.split(","):
        path, sky, extra = scenes[name]
        pl = probes(path, args.probes)
        spp = args.spp * SPP_FACTOR[name]
        cache = os.path.join(cache_dir, f"{name}-{args.probes}-{spp}-{os.path.getsize(path)}.npz")
        ref, ref_err, ref_s = reference_at(path, pl, spp, sky, cache)
        rl = lum(ref)
        visible = rl > 0.01 * rl.mean()
        noise = float((lum(ref_err)[visible]).mean() / rl[visible].mean())
        print(f"{name}: {len(pl)} probes ({(~visible).sum()} unlit, left out), reference {spp} spp in {ref_s:.0f} s, noise {100 * noise:.2f} %", flush=True)
        wanted = set(args.knobs.split(",")) if args.knobs else None
        level = name == "pandora"
        presets = PRESETS if not args.quick else ["draft", "medium"]
        configs = [("preset", p, ["--quality", p]) for p in presets]
        if args.point is not None:
            configs = [("point", args.point, args.point.split())]
        configs = [c for c in configs if wanted is None or "preset" in wanted]
        more = {} if args.quick or level or args.point is not None else EXTRA_SWEEPS
        knob_sweeps = [(k, ({}, k, v)) for k, v in sweeps.items()] if args.point is None else []
        if level and args.point is None:
            knob_sweeps = [(f"{k}@production", (LEVEL_BASE, k, v)) for k, v in LEVEL_SWEEPS.items()]
        for label, (base, knob, values) in knob_sweeps + list(more.items()):
            if wanted is not None and label not in wanted and label.split("@")[0] not in wanted:
                continue
            for v in values:
                k = dict(MEDIUM)
                k.update(base)
                k[knob] = v
                if level and knob != "refine-hemicube":
                    # The refinement's hemicube follows the hemicube as in a level's default.
                    k["refine-hemicube"] = -(-(k["hemicube"] * 5 // 6) // 2) * 2
                configs.append((label, v, flags_for(k)))
        for knob, value, flags in configs:
            out = os.path.join(work, f"{name}-{knob}-{value}")
            wall, peak, report = run_bake(binary, path, out, flags + extra)
            stem = os.path.splitext(os.path.basename(path))[0]
            vals = read_bake(os.path.join(out, f"{stem}.gltf"), pl)
            mean_err, p95 = error(vals, ref, visible)
            c = report["counters"]
            row = {"scene": name, "knob": knob, "value": value, "seconds": round(wall, 3),
                   "rays": c["hemicube_rays"] + c["shadow_rays"] + c.get("emitter_rays", 0), "peak_mib": round(peak, 1),
                   "texels": report["elements"], "error": round(mean_err, 5), "p95_error": round(p95, 5),
                   "reference_noise": round(noise, 5)}
            rows.append(row)
            print(f"  {knob:>13} {str(value):>7}: {wall:7.2f} s, {row['rays'] / 1e6:8.1f} Mrays, {peak:7.1f} MiB, "
                  f"{row['texels']:7d} texels, error {100 * mean_err:6.2f} % (p95 {100 * p95:6.2f} %)", flush=True)
            shutil.rmtree(out)
        if args.cycles_from:
            with open(args.cycles_from, newline="") as f:
                for r in csv.DictReader(f):
                    if r["scene"] == name and r["knob"] == "cycles":
                        rows.append({k: (float(v) if k in ("seconds", "error", "p95_error", "reference_noise") else
                                         int(v) if k == "value" else v) for k, v in r.items()})
        if args.cycles:
            import cycles_bake

            for samples in (int(x) for x in args.cycles_samples.split(",")):
                wall, vals = cycles_bake.bake(path, pl, samples, sky, work)
                mean_err, p95 = error(vals, ref, visible)
                rows.append({"scene": name, "knob": "cycles", "value": samples, "seconds": round(wall, 3), "rays": "",
                             "peak_mib": "", "texels": "", "error": round(mean_err, 5), "p95_error": round(p95, 5),
                             "reference_noise": round(noise, 5)})
                print(f"  {'cycles':>13} {samples:>7}: {wall:7.2f} s, error {100 * mean_err:6.2f} % (p95 {100 * p95:6.2f} %)", flush=True)
    # The level's curve is a file of its own: a run of the boxes does not overwrite it, nor it theirs.
    stem = "level_accuracy_time" if set(args.scenes.split(",")) == {"pandora"} else "accuracy_time"
    if args.point is None:
        write_outputs(rows, args.out, stem)
    shutil.rmtree(work, ignore_errors=True)


def write_outputs(rows, out, stem="accuracy_time"):
    with open(os.path.join(out, f"{stem}.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.2 * len(scenes), 4.6), squeeze=False)
    for ax, s in zip(axes[0], scenes):
        mine = [r for r in rows if r["scene"] == s]
        for knob in dict.fromkeys(r["knob"] for r in mine):
            pts = [r for r in mine if r["knob"] == knob]
            xs, ys = [r["seconds"] for r in pts], [r["error"] for r in pts]
            if knob == "preset":
                ax.plot(xs, ys, "k*-", ms=11, label="presets", zorder=5)
                for r in pts:
                    ax.annotate(r["value"], (r["seconds"], r["error"]), textcoords="offset points", xytext=(5, 5), fontsize=8)
            else:
                ax.plot(xs, ys, "o-" if knob != "cycles" else "s--", label=knob, alpha=0.85)
        noise = mine[0]["reference_noise"]
        ax.axhline(noise, color="grey", lw=0.8, ls=":", label="reference noise")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s, 2 cores)")
        ax.set_ylabel("mean |bake − reference| / mean reference")
        ax.set_title(s)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"{stem}.png"), dpi=110)
    with open(os.path.join(out, f"{stem}.md"), "w") as f:
        f.write("| scene | knob | value | time (s) | rays (M) | peak (MiB) | texels | mean error | p95 error |\n|---|---|---|---|---|---|---|---|---|\n")
        for r in rows:
            rays = f"{r['rays'] / 1e6:.1f}" if r["rays"] != "" else "–"
            f.write(f"| {r['scene']} | {r['knob']} | {r['value']} | {r['seconds']:.2f} | {rays} | {r['peak_mib'] or '–'} | "
                    f"{r['texels'] or '–'} | {100 * r['error']:.2f} % | {100 * r['p95_error']:.2f} % |\n")
    print(f"curve: wrote {out}/{stem}.csv, .png and .md")


if __name__ == "__main__":
    main()
