// Reads the bake's probes.json into three.js LightProbes, as an engine would, and evaluates each
// probe's irradiance in the directions ?dirs= gives (JSON, unit vectors): window.probeResult then
// holds {basis, values: [[[r, g, b] per direction] per probe]} for tools/viewer/probes.mjs.
import * as THREE from 'three';

try {
  const params = new URLSearchParams(location.search);
  const dirs = JSON.parse(params.get('dirs'));
  const set = await (await fetch('/bake/probes.json')).json();
  const values = set.probes.map((p) => {
    const probe = new THREE.LightProbe();
    probe.sh.fromArray(p.sh.flat());
    return dirs.map((d) => probe.sh.getIrradianceAt(new THREE.Vector3(...d), new THREE.Vector3()).toArray());
  });
  window.probeResult = { basis: set.basis, values };
} catch (e) {
  window.probeResult = { error: String(e) };
}
