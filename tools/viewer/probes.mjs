#!/usr/bin/env node
// Evaluates a bake's probes.json in headless Chromium through three.js's LightProbe
// (SphericalHarmonics3.getIrradianceAt) in the given directions and prints the irradiances (JSON):
//   node tools/viewer/probes.mjs baked/ '[[0,1,0],[1,0,0]]'
import { pageResult } from './browser.mjs';

const [dir, dirs] = process.argv.slice(2);
if (!dir || !dirs) {
  console.error("usage: node tools/viewer/probes.mjs BAKED_DIR '[[x,y,z], …]'");
  process.exit(2);
}
try {
  const r = await pageResult(dir, `/probes.html?dirs=${encodeURIComponent(dirs)}`, 'probeResult');
  console.log(JSON.stringify(r));
} catch (e) {
  console.error(`probes: ${dir}: ${e.message ?? e}`);
  process.exit(1);
}
