"""Reference irradiance for a bake, computed independently with Mitsuba 3, and the bake's error.

    tools/.venv-ref/bin/python tools/reference.py baked/Scene.gltf [--spp 512] [--json OUT.json]
    tools/.venv-ref/bin/python tools/reference.py baked/Scene.gltf --points P.json --json OUT.json

Reads only the output contract: the baked glTF (geometry, materials, MOZ_lightmap and its UV set,
KHR_lights_punctual), the EXR lightmaps, and report.json beside it for the --sky the bake used.
At every lightmap texel whose centre lies inside a triangle it computes the irradiance H at the
texel's surface point: direct light by emitter sampling (area emitters, point and directional
lights, the sky; occlusion included) plus indirect light by cosine-sampled rays continued as
unbiased paths (Mitsuba's path tracer, Russian roulette off, depth bounded so ρ_max^depth < 1e-4),
Lambertian materials as bake reads them (base colour factor × (1 − metallic), emissive factor ×
strength; back faces absorb and do not emit). It prints per material the mean and 95th-percentile
relative error |bake − reference| / reference of the lightmap texels, the bias (mean bake /
mean reference), and the reference's own noise (its standard error, relative).

--points FILE.json evaluates at given points instead ({"points": [[x,y,z],...], "normals": [...]}).
--probes probes.json checks the bake's irradiance probes: at each probe it traces Mitsuba's
incident radiance along --directions uniformly spread directions (a Fibonacci sphere, one path
each), projects it onto the same SH l ≤ 2 basis, and compares E(n) = Σ Â_l c_lm Y_lm(n) over the
26 directions of a 3 × 3 × 3 neighbourhood with the bake's (mean |difference| over the mean
irradiance, on luminance); it also computes Mitsuba's irradiance
itself for those 26 normals, which says what the l ≤ 2 truncation costs.
--json writes everything (per texel: material, texel, point, bake and reference values).

Not modelled (the tool says so and stops): base colour or emissive textures, alpha, spot lights,
light range, --sky-exr. Mitsuba's ray offsets are absolute, so the scene is first mapped into a
unit box (point-light intensities scaled to match).
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gltf_lite  # noqa: E402


def fail(msg):
    print(f"reference: {msg}", file=sys.stderr)
    sys.exit(1)


def read_exr(path):
    import OpenEXR

    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch:
            return np.asarray(ch["RGB"].pixels, dtype=np.float64)
        return np.stack([np.asarray(ch[c].pixels, dtype=np.float64) for c in "RGB"], axis=-1)


def read_lightmap(doc, moz, base):
    """A material's lightmap as irradiance: its MOZ_lightmap image (relative to `base`) × intensity."""
    import urllib.parse

    uri = doc["images"][doc["textures"][moz["index"]]["source"]]["uri"]
    return read_exr(os.path.join(base, urllib.parse.unquote(uri))) * float(moz.get("intensity", 1.0))


class Reference:
    """A glTF scene in Mitsuba, mapped into the unit box, answering irradiance at world points."""

    def __init__(self, mi, dr, doc, prims, lights, sky):
        self.mi, self.dr = mi, dr
        lo, hi = gltf_lite.bounds(prims)
        self.lo, self.scale = lo, max(float(np.linalg.norm(hi - lo)), 1e-30)
        self.scene, rho_max = build_scene(mi, doc, prims, lights, sky, lo, self.scale)
        # Roulette off: paths end where ρ_max^depth < 1e-4.
        self.depth = 1 if rho_max <= 0 else min(4096, max(2, math.ceil(math.log(1e-4) / math.log(min(rho_max, 0.9999))) + 1))

    def at(self, points, normals, spp, seed):
        """Mean and standard error of H (RGB) at world-space points with unit normals."""
        return irradiance(self.mi, self.dr, self.scene, (points - self.lo) / self.scale, normals, spp, self.depth, seed)


def texel_points(doc, prims, base):
    """Every lightmap texel centre inside a triangle: (material, x, y, point, normal, bake value)."""
    out = {"material": [], "x": [], "y": [], "p": [], "n": [], "bake": []}
    images = {}
    for prim in prims:
        mat = gltf_lite.material_model(doc, prim.material)
        moz = mat["lightmap"]
        if not moz:
            continue
        key = prim.material
        if key not in images:
            images[key] = read_lightmap(doc, moz, base)
        img = images[key]
        h, w, _ = img.shape
        uv = prim.texcoords[moz.get("texCoord", 1)] * np.array([w, h])
        normals, areas = prim.face_normals()
        for t, tri in enumerate(prim.triangles):
            if areas[t] <= 0:
                continue
            a, b, c = uv[tri]
            lo = np.floor(np.minimum(np.minimum(a, b), c) - 0.5).astype(int)
            hi = np.ceil(np.maximum(np.maximum(a, b), c) - 0.5).astype(int)
            xs = np.arange(max(lo[0], 0), min(hi[0], w - 1) + 1)
            ys = np.arange(max(lo[1], 0), min(hi[1], h - 1) + 1)
            if len(xs) == 0 or len(ys) == 0:
                continue
            gx, gy = np.meshgrid(xs, ys)
            px, py = gx.ravel() + 0.5, gy.ravel() + 0.5
            d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
            if abs(d) < 1e-12:
                continue
            l0 = ((b[1] - c[1]) * (px - c[0]) + (c[0] - b[0]) * (py - c[1])) / d
            l1 = ((c[1] - a[1]) * (px - c[0]) + (a[0] - c[0]) * (py - c[1])) / d
            l2 = 1.0 - l0 - l1
            inside = (l0 > 1e-6) & (l1 > 1e-6) & (l2 > 1e-6)
            if not inside.any():
                continue
            pa, pb, pc = prim.positions[tri]
            pts = l0[inside, None] * pa + l1[inside, None] * pb + l2[inside, None] * pc
            ix, iy = gx.ravel()[inside], gy.ravel()[inside]
            out["material"] += [mat["name"]] * len(ix)
            out["x"] += ix.tolist()
            out["y"] += iy.tolist()
            out["p"].append(pts)
            out["n"].append(np.repeat(normals[t][None, :], len(ix), axis=0))
            out["bake"].append(img[iy, ix])
    if not out["p"]:
        fail("no lightmap texel centre lies inside a triangle (is this a bake?)")
    for k in ("p", "n", "bake"):
        out[k] = np.concatenate(out[k])
    return out


def build_scene(mi, doc, prims, lights, sky, lo, scale):
    """The scene in Mitsuba, mapped into the unit box (p − lo) / scale."""
    import tempfile

    folder = tempfile.mkdtemp(prefix="bake-reference-")
    d = {"type": "scene"}
    rho_max = 0.0
    for i, prim in enumerate(prims):
        mat = gltf_lite.material_model(doc, prim.material)
        for what in ("albedo_texture", "emission_texture"):
            if mat[what]:
                fail(f"material {mat['name']!r} has a {what.replace('_', ' ')}: the reference models factors only")
        if mat["alpha"] == "MASK":
            fail(f"material {mat['name']!r} is alphaMode MASK: the reference does not model alpha")
        if not len(prim.triangles):
            continue
        v = (prim.positions - lo) / scale
        path = os.path.join(folder, f"m{i}.ply")
        write_ply(path, v, prim.triangles)
        shape = {"type": "ply", "filename": path, "face_normals": True,
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": mat["albedo"].tolist()}}}
        rho_max = max(rho_max, float(mat["albedo"].max()))
        if mat["emission"].max() > 0:
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": mat["emission"].tolist()}}
        d[f"mesh{i}"] = shape
    for k, l in enumerate(lights):
        spec = l["spec"]
        colour = np.array(spec.get("color", [1, 1, 1]), dtype=np.float64) * float(spec.get("intensity", 1.0))
        if "range" in spec:
            fail("a light has a range: the reference does not model the range window")
        if spec["type"] == "point":
            d[f"light{k}"] = {"type": "point", "position": ((l["position"] - lo) / scale).tolist(),
                              "intensity": {"type": "rgb", "value": (colour / scale**2).tolist()}}
        elif spec["type"] == "directional":
            d[f"light{k}"] = {"type": "directional", "direction": l["direction"].tolist(),
                              "irradiance": {"type": "rgb", "value": colour.tolist()}}
        else:
            fail("spot lights are not modelled by the reference (Mitsuba's falloff differs from glTF's)")
    if max(sky) > 0:
        d["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": list(sky)}}
    return mi.load_dict(d), rho_max


def write_ply(path, v, f):
    with open(path, "wb") as out:
        out.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
                   "property float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n"
                   % (len(v), len(f))).encode())
        out.write(v.astype("<f4").tobytes())
        faces = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        faces["n"] = 3
        faces["i"] = f
        out.write(faces.tobytes())


def irradiance(mi, dr, scene, points, normals, spp, depth, seed, lanes=1 << 20):
    """Mean and standard error of H at each point (unit-box coordinates), RGB."""
    n = len(points)
    integrator = mi.load_dict({"type": "path", "max_depth": depth, "rr_depth": depth + 1, "hide_emitters": False})
    total = np.zeros((n, 3))
    total_sq = np.zeros((n, 3))
    per = max(1, min(spp, lanes // max(n, 1)))
    done = 0
    pass_index = 0
    while done < spp:
        k = min(per, spp - done)
        rep_p = np.repeat(points, k, axis=0)
        rep_n = np.repeat(normals, k, axis=0)
        m = len(rep_p)
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed * 7919 + pass_index, m)
        it = dr.zeros(mi.SurfaceInteraction3f, m)
        it.p = mi.Point3f(*(rep_p[:, j].astype(np.float32) for j in range(3)))
        it.n = mi.Normal3f(*(rep_n[:, j].astype(np.float32) for j in range(3)))
        it.sh_frame = mi.Frame3f(it.n)
        it.wi = mi.Vector3f(0, 0, 1)
        it.time = 0.0
        # Direct: one emitter sample per lane.
        ds, weight = scene.sample_emitter_direction(it, sampler.next_2d(), True)
        cos = dr.maximum(dr.dot(ds.d, it.n), 0.0)
        direct = weight * cos
        # Indirect: a cosine-sampled ray continued as a path; its first hit's own emission (or the
        # sky, on a miss) is direct light, already counted.
        local = mi.warp.square_to_cosine_hemisphere(sampler.next_2d())
        ray = it.spawn_ray(it.sh_frame.to_world(local))
        si = scene.ray_intersect(ray)
        first = si.emitter(scene).eval(si)
        radiance, _, _ = integrator.sample(scene, sampler, ray)
        indirect = (radiance - first) * math.pi
        h = direct + indirect
        hv = np.stack([np.asarray(h[j]) for j in range(3)], axis=1).astype(np.float64).reshape(n, k, 3)
        total += hv.sum(axis=1)
        total_sq += (hv * hv).sum(axis=1)
        done += k
        pass_index += 1
    mean = total / spp
    var = np.maximum(total_sq / spp - mean * mean, 0.0)
    return mean, np.sqrt(var / max(spp - 1, 1))


# SH l ≤ 2 in three.js's order and normalisation, and the cosine lobe's band factors (src/probes.rs).
BANDS = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)


def sh_basis(d):
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    return np.stack([np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * z, 0.488603 * x, 1.092548 * x * y,
                     1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z, 0.546274 * (x * x - y * y)], axis=1)


def sh_irradiance(sh, normals):
    """E(n) (RGB) of nine RGB coefficients at unit normals."""
    return (sh_basis(normals) * BANDS) @ sh


def fibonacci_sphere(n):
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r = np.sqrt(np.maximum(0, 1 - z * z))
    phi = k * math.pi * (3 - math.sqrt(5))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def neighbours26():
    d = np.array([(x, y, z) for z in (-1, 0, 1) for y in (-1, 0, 1) for x in (-1, 0, 1) if (x, y, z) != (0, 0, 0)], float)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def incident_sh(ref, point, dirs, seed):
    """SH projection of Mitsuba's incident radiance at a world point over uniform directions `dirs`."""
    mi, dr = ref.mi, ref.dr
    integrator = mi.load_dict({"type": "path", "max_depth": ref.depth, "rr_depth": ref.depth + 1, "hide_emitters": False})
    m = len(dirs)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, m)
    o = (np.asarray(point, float) - ref.lo) / ref.scale
    ray = mi.Ray3f(mi.Point3f(*(np.full(m, o[j], dtype=np.float32) for j in range(3))),
                   mi.Vector3f(*(dirs[:, j].astype(np.float32) for j in range(3))))
    radiance, _, _ = integrator.sample(ref.scene, sampler, ray)
    l = np.stack([np.asarray(radiance[j]) for j in range(3)], axis=1).astype(np.float64)
    return (sh_basis(dirs) * (4 * math.pi / m)).T @ l


def check_probes(ref, path, n_dirs, spp, seed, intensity):
    """Each probe of probes.json against Mitsuba: the projection's E(n) and the exact irradiance."""
    with open(path) as f:
        probes = json.load(f)["probes"]
    dirs, normals = fibonacci_sphere(n_dirs), neighbours26()
    out = []
    for k, p in enumerate(probes):
        bake = sh_irradiance(np.array(p["sh"], float) * intensity, normals)
        sh_ref = incident_sh(ref, p["position"], dirs, seed * 7919 + k)
        projected = sh_irradiance(sh_ref, normals)
        pts = np.repeat(np.array([p["position"]], float), len(normals), axis=0)
        exact, _ = ref.at(pts, normals, spp, seed + k)
        # Mean |difference| over the 26 directions against their mean irradiance: SH l ≤ 2 rings to
        # near zero (or below) on a probe's dark side, where a ratio per direction says nothing.
        rel = lambda a, b: float(np.mean(np.abs(luminance(a) - luminance(b))) / max(np.mean(np.abs(luminance(b))), 1e-300))  # noqa: E731
        out.append({"position": p["position"], "node": p.get("node"), "bake": bake.tolist(),
                    "projected": projected.tolist(), "exact": exact.tolist(),
                    "bake_against_projected": rel(bake, projected), "projected_against_exact": rel(projected, exact),
                    "bake_against_exact": rel(bake, exact)})
        print(f"probe {k} at {np.round(p['position'], 3).tolist()}: bake against Mitsuba's projection "
              f"{100 * out[-1]['bake_against_projected']:.2f} %, the projection against Mitsuba's irradiance "
              f"{100 * out[-1]['projected_against_exact']:.2f} %")
    return out


def luminance(c):
    return c @ np.array([0.2126, 0.7152, 0.0722])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--spp", type=int, default=512, help="samples per point (each: one emitter sample and one path)")
    ap.add_argument("--points", help="evaluate at these points instead of the lightmap texels")
    ap.add_argument("--json", help="write per-point results here")
    ap.add_argument("--probes", help="check this probes.json (the bake's) against Mitsuba's incident radiance")
    ap.add_argument("--directions", type=int, default=400000, help="directions per probe for --probes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--variant", default="llvm_ad_rgb", help="Mitsuba variant (scalar_rgb works without LLVM, slowly)")
    args = ap.parse_args()

    import drjit as dr
    import mitsuba as mi

    try:
        mi.set_variant(args.variant)
    except Exception as e:  # noqa: BLE001
        fail(f"Mitsuba variant {args.variant} is unavailable ({e}); install libllvm19 or pass --variant scalar_rgb")

    path = os.path.abspath(args.scene)
    base = os.path.dirname(path)
    doc, prims, lights = gltf_lite.load(path)
    sky = [0.0, 0.0, 0.0]
    report_path = os.path.join(base, "report.json")
    if os.path.exists(report_path):
        with open(report_path) as f:
            settings = json.load(f).get("settings", {})
        sky = settings.get("sky", sky)
        if settings.get("sky_map"):
            fail("the bake used --sky-exr, which the reference does not model")
    t0 = time.time()
    ref = Reference(mi, dr, doc, prims, lights, sky)
    depth = ref.depth

    if args.probes:
        units = json.load(open(report_path)).get("units", "irradiance") if os.path.exists(report_path) else "irradiance"
        intensity = math.pi if units == "radiance" else 1.0
        result = check_probes(ref, args.probes, args.directions, args.spp, args.seed, intensity)
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"probes": result, "directions": args.directions, "spp": args.spp, "depth": depth,
                           "seconds": time.time() - t0}, f)
        print(f"reference: {len(result)} probes, {args.directions} directions each, {time.time() - t0:.1f} s")
        return

    if args.points:
        with open(args.points) as f:
            q = json.load(f)
        pts, nrm = np.array(q["points"], dtype=np.float64), np.array(q["normals"], dtype=np.float64)
        mean, err = ref.at(pts, nrm, args.spp, args.seed)
        result = {"reference": mean.tolist(), "standard_error": err.tolist(), "spp": args.spp, "depth": depth,
                  "seconds": time.time() - t0}
        if args.json:
            with open(args.json, "w") as f:
                json.dump(result, f)
        print(f"reference: {len(pts)} points, {args.spp} spp, depth {depth}, {time.time() - t0:.1f} s")
        return

    tx = texel_points(doc, prims, base)
    mean, err = ref.at(tx["p"], tx["n"], args.spp, args.seed)
    seconds = time.time() - t0
    ref_l, bake_l, err_l = luminance(mean), luminance(tx["bake"]), luminance(err)
    names = np.array(tx["material"])
    rows = []
    print(f"reference: {len(ref_l)} texels, {args.spp} spp, path depth ≤ {depth}, {seconds:.1f} s (Mitsuba {mi.__version__} {args.variant})")
    print(f"{'material':<28} {'texels':>7} {'mean rel err':>12} {'p95 rel err':>11} {'bias':>8} {'ref noise':>9}")
    for name in sorted(set(names)):
        sel = names == name
        r, b, e = ref_l[sel], bake_l[sel], err_l[sel]
        floor = 1e-3 * max(float(r.mean()), 1e-300)
        use = r > floor
        rel = np.abs(b[use] - r[use]) / r[use]
        row = {
            "material": name,
            "texels": int(sel.sum()),
            "compared": int(use.sum()),
            "mean_relative_error": float(rel.mean()) if use.any() else None,
            "p95_relative_error": float(np.percentile(rel, 95)) if use.any() else None,
            "bias": float(b.mean() / max(r.mean(), 1e-300)),
            "reference_noise": float((e[use] / r[use]).mean()) if use.any() else None,
        }
        rows.append(row)
        fmt = lambda v, p="%": "–" if v is None else (f"{100 * v:.2f} %" if p == "%" else f"{v:.4f}")  # noqa: E731
        print(f"{name[:28]:<28} {row['texels']:>7} {fmt(row['mean_relative_error']):>12} {fmt(row['p95_relative_error']):>11} "
              f"{row['bias']:>8.4f} {fmt(row['reference_noise']):>9}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"spp": args.spp, "depth": depth, "seconds": seconds, "materials": rows,
                       "texels": {"material": tx["material"], "x": tx["x"], "y": tx["y"], "point": tx["p"].tolist(),
                                  "bake": tx["bake"].tolist(), "reference": mean.tolist(),
                                  "standard_error": err.tolist()}}, f)


if __name__ == "__main__":
    main()
