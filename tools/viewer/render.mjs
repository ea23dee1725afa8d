#!/usr/bin/env node
// Renders a bake in headless Chromium as the viewer shows it, from report.json's preview camera
// and exposure, to a PNG:   node tools/viewer/render.mjs baked/scene.gltf out.png
// Uses Debian's chromium (or $CHROMIUM) through puppeteer-core; no browser is downloaded.
import { writeFile } from 'node:fs/promises';
import { basename, dirname } from 'node:path';
import { launch } from './browser.mjs';
import { serve } from './server.mjs';

const [gltf, out] = process.argv.slice(2);
if (!gltf || !out) {
  console.error('usage: node tools/viewer/render.mjs BAKED.gltf OUT.png');
  process.exit(2);
}
const { server, url } = await serve(dirname(gltf));
const browser = await launch();
let code = 0;
try {
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  await page.goto(`${url}/?render&gltf=/bake/${encodeURIComponent(basename(gltf))}`);
  await page.waitForFunction(() => window.bakeRendered, { timeout: 120000 });
  const r = await page.evaluate(() => window.bakeRendered);
  if (r.error) throw new Error(`${r.error}${errors.length ? `; ${errors.join('; ')}` : ''}`);
  await writeFile(out, Buffer.from(r.png.split(',')[1], 'base64'));
  console.log(`${out}: ${r.materials} material(s), ${r.withLightmap} with a lightmap`);
} catch (e) {
  console.error(`render: ${gltf}: ${e.message ?? e}`);
  code = 1;
} finally {
  await browser.close();
  server.close();
}
process.exit(code);
