"""Blender Cycles as the peer of the accuracy–time curve (tools/curve.py --cycles), run with
Blender 5's Python module in tools/.venv-bpy (Blender 3.4's Cycles mis-samples the one-sided
emission this needs). Checked on two unit squares at distance 1: centre 0.747 and mean 0.621 of
π × the pass against Lambert's 0.752 and bake's 0.621.

Not yet trustworthy on the Cornell box: there the mean over 1000 probes agrees with the reference
within 0.5 %, but single probes differ by 32 % on average at 64 and at 256 samples alike (so it is
not noise), and per material Cycles gets 0.74 (the boxes) to 1.35 (the emitter) of bake's light.
Something in the set-up differs for that scene (not the sides: its NORMAL attributes agree with
the winding everywhere; the Cycles and bake lightmaps correlate 0.78–0.93 texel by texel). The
curve publishes no Cycles figure until that is found.
"""
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import gltf_lite  # noqa: E402
import reference  # noqa: E402


def bake(scene_path, probe_list, samples, sky, work):
    """(seconds in Cycles' bake operator, irradiance at each probe) for a Cycles bake of `scene_path`
    on the lightmap UVs of bake's own medium-preset bake of it."""
    import curve

    base = os.path.join(work, "cycles-layout")
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    gltf = os.path.join(base, f"{stem}.gltf")
    if not os.path.exists(gltf):
        flags = ["--sky", str(sky[0])] if max(sky) > 0 else []
        curve.run_bake(os.path.join(REPO, "target", "release", "bake"), scene_path, base, flags)
    out = os.path.join(work, f"cycles-{samples}")
    shutil.rmtree(out, ignore_errors=True)
    cmd = [os.path.join(HERE, ".venv-bpy", "bin", "python"), os.path.join(HERE, "cycles_bake_blender.py"),
           gltf, out, str(samples)] + [str(x) for x in sky]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not os.path.exists(os.path.join(out, "timing.json")):
        sys.exit(f"cycles: Blender failed: {r.stderr[-2000:]}")
    with open(os.path.join(out, "timing.json")) as f:
        seconds = json.load(f)["seconds"]
    doc, prims, _ = gltf_lite.load(gltf)
    by_key = {(p.node, p.primitive): p for p in prims}
    images = {}
    vals = []
    for key, t, bary, _, _ in probe_list:
        p = by_key[key]
        moz = gltf_lite.material_model(doc, p.material)["lightmap"]
        if p.material not in images:
            images[p.material] = reference.read_exr(os.path.join(out, f"{p.material}.exr")) * np.pi
        uv = bary @ p.texcoords[moz.get("texCoord", 1)][p.triangles[t]]
        vals.append(curve.bilinear(images[p.material], uv))
    print(f"    (Blender process {wall:.1f} s, bake operator {seconds:.1f} s)", flush=True)
    return seconds, np.array(vals)
