"""Blender Cycles as the peer of the accuracy–time curve (tools/curve.py --cycles), run with
Blender 5's Python module in tools/.venv-bpy. Checked on two unit squares at distance 1: the mean
of π × the pass is bake's within 0.03 % (bake is 0.3 % from Lambert's formula).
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
    # Cycles' pass is H / π, one EXR per glTF material index.
    vals = curve.read_bake(gltf, probe_list, lambda material, moz: np.load(os.path.join(out, f"{material}.npy")) * np.pi)
    print(f"    (Blender process {wall:.1f} s, bake operator {seconds:.1f} s)", flush=True)
    return seconds, vals
