#!/usr/bin/env node
// Runs tools/viewer/README.md's light-group mixing snippet in headless Chromium against a `--light-groups`
// bake and prints what it mixed against the full lightmap (JSON):
//   node tools/viewer/snippet.mjs tools/viewer/README.md baked/scene.gltf
import { readFile } from 'node:fs/promises';
import { basename, dirname } from 'node:path';
import { pageResult } from './browser.mjs';

const [readme, gltf] = process.argv.slice(2);
if (!readme || !gltf) {
  console.error('usage: node tools/viewer/snippet.mjs tools/viewer/README.md BAKED.gltf');
  process.exit(2);
}
const text = await readFile(readme, 'utf8');
const section = text.slice(text.indexOf('## Light groups'));
const code = section.match(/```js\n([\s\S]*?)```/)?.[1];
if (!code) {
  console.error(`snippet: no js block under "## Light groups" in ${readme}`);
  process.exit(1);
}
try {
  const path = `/snippet.html?gltf=/bake/${encodeURIComponent(basename(gltf))}`;
  const r = await pageResult(dirname(gltf), path, 'snippetResult', (page) =>
    page.evaluateOnNewDocument((c) => { window.snippetCode = c; }, code));
  console.log(JSON.stringify(r));
} catch (e) {
  console.error(`snippet: ${gltf}: ${e.message ?? e}`);
  process.exit(1);
}
