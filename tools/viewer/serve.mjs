#!/usr/bin/env node
// Serves a bake and opens it in the browser:  node tools/viewer/serve.mjs baked/ [--port N]
// (BAKED may also be the .gltf/.glb itself; with several in the folder the plain one is shown,
// `<stem>.web.gltf` with ?gltf=/bake/<stem>.web.gltf). Ctrl-C stops it.
import { readdir, stat } from 'node:fs/promises';
import { basename, dirname } from 'node:path';
import { spawn } from 'node:child_process';
import { serve } from './server.mjs';

const args = process.argv.slice(2);
const target = args.find((a) => !a.startsWith('--'));
const port = Number(args[args.indexOf('--port') + 1]) || 8080;
if (!target) {
  console.error('usage: node tools/viewer/serve.mjs BAKED_FOLDER_OR_GLTF [--port N]');
  process.exit(2);
}
let dir = target;
let file;
if ((await stat(target)).isDirectory()) {
  const names = (await readdir(target)).filter((n) => /\.(gltf|glb)$/i.test(n));
  file = names.find((n) => !/\.web\.(gltf|glb)$/i.test(n)) ?? names[0];
} else {
  dir = dirname(target);
  file = basename(target);
}
if (!file) {
  console.error(`serve: no .gltf or .glb in ${target}`);
  process.exit(1);
}
const { url } = await serve(dir, port);
const page = `${url}/?gltf=/bake/${encodeURIComponent(file)}`;
console.log(`serving ${dir} at ${page}`);
const opener = process.platform === 'darwin' ? 'open' : process.platform === 'win32' ? 'start' : 'xdg-open';
spawn(opener, [page], { stdio: 'ignore', detached: true }).on('error', () => {}).unref();
