// A static server for the viewer: / is tools/viewer, /three/ is tools/node_modules/three, /bake/
// (and /baked/, as the README's snippets name it) is the bake's folder. Only files below those
// roots are served.
import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = fileURLToPath(new URL('.', import.meta.url));
const types = {
  '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.mjs': 'text/javascript',
  '.json': 'application/json', '.gltf': 'model/gltf+json', '.glb': 'model/gltf-binary',
  '.bin': 'application/octet-stream', '.png': 'image/png', '.jpg': 'image/jpeg', '.jpeg': 'image/jpeg',
  '.webp': 'image/webp', '.ktx2': 'image/ktx2', '.exr': 'image/x-exr',
};

export async function serve(bakeDir, port = 0) {
  const roots = [
    ['/three/', resolve(here, '../node_modules/three')],
    ['/bake/', resolve(bakeDir)],
    // The README's snippets fetch 'baked/…' beside the page.
    ['/baked/', resolve(bakeDir)],
    ['/', resolve(here)],
  ];
  try {
    await stat(join(roots[0][1], 'build/three.module.js'));
  } catch {
    throw new Error('three.js is not installed: run `npm install` in tools/ (tools/package.json pins it)');
  }
  const server = createServer(async (req, res) => {
    const path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
    const [prefix, root] = roots.find(([p]) => path.startsWith(p));
    const file = normalize(join(root, path.slice(prefix.length) || 'index.html'));
    if (file !== root && !file.startsWith(root + sep)) {
      res.writeHead(403).end();
      return;
    }
    try {
      const body = await readFile(file);
      res.writeHead(200, { 'content-type': types[extname(file).toLowerCase()] ?? 'application/octet-stream' });
      res.end(body);
    } catch {
      res.writeHead(404).end();
    }
  });
  await new Promise((ok) => server.listen(port, '127.0.0.1', ok));
  return { server, url: `http://127.0.0.1:${server.address().port}` };
}
