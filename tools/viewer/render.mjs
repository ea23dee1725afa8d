#!/usr/bin/env node
// Renders a bake in headless Chromium as the viewer shows it, from report.json's preview camera
// and exposure, to a PNG:   node tools/viewer/render.mjs baked/scene.gltf out.png [QUERY]
// (QUERY is added to the page's, e.g. sphere=x,y,z to place the probe-lit sphere).
// Uses Debian's chromium (or $CHROMIUM) through puppeteer-core; no browser is downloaded.
import { writeFile } from 'node:fs/promises';
import { basename, dirname } from 'node:path';
import { pageResult } from './browser.mjs';

const [gltf, out, query] = process.argv.slice(2);
if (!gltf || !out) {
  console.error('usage: node tools/viewer/render.mjs BAKED.gltf OUT.png');
  process.exit(2);
}
try {
  const path = `/?render&gltf=/bake/${encodeURIComponent(basename(gltf))}${query ? `&${query}` : ''}`;
  const r = await pageResult(dirname(gltf), path, 'bakeRendered');
  await writeFile(out, Buffer.from(r.png.split(',')[1], 'base64'));
  console.log(`${out}: ${r.materials} material(s), ${r.withLightmap} with a lightmap`);
} catch (e) {
  console.error(`render: ${gltf}: ${e.message ?? e}`);
  process.exit(1);
}
