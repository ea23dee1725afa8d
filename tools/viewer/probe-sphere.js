// A sphere lit by the bake's irradiance probes (probes.json beside the glTF), as a moving object
// in an engine is: a three.js LightProbe whose coefficients follow the sphere, trilinear over the
// probe grid's kept nodes (the weights of dropped nodes shared among the others), or from the
// nearest probe where there is no grid. Only the sphere reads it: the baked scene is unlit.
import * as THREE from 'three';

// The nine RGB coefficients (27 numbers) at world point p.
export function shAt(set, p) {
  const out = new Array(27).fill(0);
  const add = (probe, w) => probe.sh.flat().forEach((c, k) => { out[k] += c * w; });
  const g = set.grid;
  if (g) {
    const f = [0, 1, 2].map((a) => Math.min(Math.max((p[a] - g.origin[a]) / g.spacing, 0), g.counts[a] - 1));
    const i0 = f.map((v, a) => Math.min(Math.floor(v), Math.max(g.counts[a] - 2, 0)));
    let total = 0;
    const taps = [];
    for (let c = 0; c < 8; c += 1) {
      const n = [0, 1, 2].map((a) => Math.min(i0[a] + ((c >> a) & 1), g.counts[a] - 1));
      const w = [0, 1, 2].reduce((m, a) => m * (((c >> a) & 1) ? f[a] - i0[a] : 1 - (f[a] - i0[a])), 1);
      const k = g.index[n[0] + g.counts[0] * (n[1] + g.counts[1] * n[2])];
      if (k >= 0 && w > 0) { taps.push([set.probes[k], w]); total += w; }
    }
    if (total > 0) {
      taps.forEach(([probe, w]) => add(probe, w / total));
      return out;
    }
  }
  let best = null;
  let near = Infinity;
  for (const probe of set.probes) {
    const d = probe.position.reduce((s, v, a) => s + (v - p[a]) ** 2, 0);
    if (d < near) { near = d; best = probe; }
  }
  if (best) add(best, 1);
  return out;
}

// Adds the sphere and its light probe to `scene` when `base` (the glTF's URL) has probes.json
// beside it; returns { sphere, moveTo(p) } or null.
export async function probeSphere(scene, base, box) {
  const set = await fetch(new URL('probes.json', base)).then((r) => (r.ok ? r.json() : null)).catch(() => null);
  if (!set || !set.probes.length) return null;
  const size = box.getSize(new THREE.Vector3()).length() || 1;
  // About a person across on a level's auto grid (pandora: 6.65 m → 1.1 m).
  const radius = set.grid ? set.grid.spacing / 6 : size / 40;
  const sphere = new THREE.Mesh(
    new THREE.SphereGeometry(radius, 64, 32),
    new THREE.MeshStandardMaterial({ color: new THREE.Color(0.8, 0.8, 0.8), roughness: 1, metalness: 0 }),
  );
  const light = new THREE.LightProbe();
  // Probes in the lightmaps' units: --units radiance wrote E/π.
  light.intensity = set.units === 'radiance' ? Math.PI : 1;
  scene.add(sphere, light);
  const moveTo = (p) => {
    sphere.position.set(...p);
    light.sh.fromArray(shAt(set, p));
  };
  const start = set.probes[Math.floor(set.probes.length / 2)].position;
  moveTo(start);
  return { sphere, moveTo, count: set.probes.length };
}
