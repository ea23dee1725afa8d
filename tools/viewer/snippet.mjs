#!/usr/bin/env node
// Runs the README's light-group mixing snippet in headless Chromium against a `--light-groups`
// bake and prints what it mixed against the full lightmap (JSON):
//   node tools/viewer/snippet.mjs README.md baked/scene.gltf
import { readFile } from 'node:fs/promises';
import { basename, dirname } from 'node:path';
import { launch } from './browser.mjs';
import { serve } from './server.mjs';

const [readme, gltf] = process.argv.slice(2);
if (!readme || !gltf) {
  console.error('usage: node tools/viewer/snippet.mjs README.md BAKED.gltf');
  process.exit(2);
}
const text = await readFile(readme, 'utf8');
const section = text.slice(text.indexOf('## Light groups'));
const code = section.match(/```js\n([\s\S]*?)```/)?.[1];
if (!code) {
  console.error(`snippet: no js block under "## Light groups" in ${readme}`);
  process.exit(1);
}
const { server, url } = await serve(dirname(gltf));
const browser = await launch();
let exit = 0;
try {
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.evaluateOnNewDocument((c) => { window.snippetCode = c; }, code);
  await page.goto(`${url}/snippet.html?gltf=/bake/${encodeURIComponent(basename(gltf))}`);
  await page.waitForFunction(() => window.snippetResult, { timeout: 120000 });
  const r = await page.evaluate(() => window.snippetResult);
  if (r.error) throw new Error(`${r.error}${errors.length ? `; ${errors.join('; ')}` : ''}`);
  console.log(JSON.stringify(r));
} catch (e) {
  console.error(`snippet: ${gltf}: ${e.message ?? e}`);
  exit = 1;
} finally {
  await browser.close();
  server.close();
}
process.exit(exit);
