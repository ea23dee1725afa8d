// Runs the Khronos glTF-Validator on a .gltf/.glb and prints its report as JSON.
// Usage: node tools/validate.mjs baked/Scene.gltf   (after `cd tools && npm install gltf-validator`)
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import { createRequire } from 'node:module';

const require = createRequire(import.meta.url);
const validator = require('gltf-validator');

const file = process.argv[2];
if (!file) {
  console.error('usage: node tools/validate.mjs FILE.gltf');
  process.exit(2);
}
const bytes = new Uint8Array(await readFile(file));
const dir = path.dirname(file);
const report = await validator.validateBytes(bytes, {
  uri: path.basename(file),
  maxIssues: 1000,
  externalResourceFunction: (uri) => readFile(path.join(dir, decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
});
console.log(JSON.stringify(report, null, 1));
