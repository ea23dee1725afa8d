// Runs the README's light-group snippet (its first ```js block under "Light groups", passed in by
// snippet.mjs as window.snippetCode) against ?gltf=URL: `material` is the first material with a
// lightmap, loaded through the MOZ_lightmap plugin; the snippet mixes its groups at weight 1 into
// `material.lightMap`, which must then be the full lightmap, texel for texel and the right way up.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { MozLightmap } from './moz-lightmap.js';

async function main() {
  const gltfUrl = new URLSearchParams(location.search).get('gltf');
  const loader = new GLTFLoader();
  loader.register((parser) => new MozLightmap(parser));
  const gltf = await loader.loadAsync(gltfUrl);
  let material;
  gltf.scene.traverse((o) => {
    if (!material && o.isMesh && o.material.lightMap) material = o.material;
  });
  if (!material) throw new Error('no material with a lightmap');
  const full = material.lightMap.image;
  const fullData = Array.from(full.data, (h) => THREE.DataUtils.fromHalfFloat(h));
  window.snippetMaterial = material;
  window.snippetGltf = gltf;
  await new Promise((done, fail) => {
    window.snippetFinished = done;
    window.snippetFailed = fail;
    const s = document.createElement('script');
    s.type = 'module';
    // Its imports stay at the module's top; the rest runs in a try so that a failure is reported.
    const lines = window.snippetCode.split('\n');
    const imports = lines.filter((l) => l.startsWith('import '));
    const body = lines.filter((l) => !l.startsWith('import '));
    s.textContent = `${imports.join('\n')}\nconst material = window.snippetMaterial;\nconst gltf = window.snippetGltf;\ntry {\n${body.join('\n')}\nwindow.snippetFinished();\n} catch (e) { window.snippetFailed(e); }`;
    s.onerror = (e) => fail(new Error(`the snippet does not load: ${e.message ?? e}`));
    document.body.appendChild(s);
  });
  const mixed = material.lightMap.image;
  if (mixed.width !== full.width || mixed.height !== full.height) {
    throw new Error(`mixed ${mixed.width}×${mixed.height}, full ${full.width}×${full.height}`);
  }
  let worst = 0;
  let peak = 0;
  for (let i = 0; i < fullData.length; i++) {
    if (i % 4 === 3) continue;
    worst = Math.max(worst, Math.abs(mixed.data[i] - fullData[i]));
    peak = Math.max(peak, fullData[i]);
  }
  return { material: material.name, width: full.width, height: full.height, worst, peak, channel: material.lightMap.channel };
}

main()
  .then((r) => { window.snippetResult = r; })
  .catch((e) => { window.snippetResult = { error: String(e.message ?? e) }; });
