// Debian's chromium (or $CHROMIUM) headless through puppeteer-core, with what a closed network
// needs (no background connections) and WebGL through SwiftShader. No browser is downloaded.
import puppeteer from 'puppeteer-core';
import { serve } from './server.mjs';

export function launch() {
  return puppeteer.launch({
    executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
    headless: true,
    args: [
      '--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update',
      '--disable-sync',
    ],
  });
}

// Serves `dir` (see server.mjs), opens `path` in headless Chromium (`setup(page)` first, if
// given) and returns the page's `window[result]` once it is set; a result with `error`, or none
// within two minutes, throws with the page's own errors.
export async function pageResult(dir, path, result, setup) {
  const { server, url } = await serve(dir);
  const browser = await launch();
  try {
    const page = await browser.newPage();
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
    if (setup) await setup(page);
    await page.goto(`${url}${path}`);
    await page.waitForFunction((k) => window[k], { timeout: 120000 }, result);
    const r = await page.evaluate((k) => window[k], result);
    if (r.error) throw new Error(`${r.error}${errors.length ? `; ${errors.join('; ')}` : ''}`);
    return r;
  } finally {
    await browser.close();
    server.close();
  }
}
