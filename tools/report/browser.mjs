// Opens a hyperskin report in Debian's Chromium, headless, through playwright-core (no browser download), with the
// network cut off: every request that is not the report's own file:// URL fails, and is recorded as a failure.
// Shared by the browser test (test/report_test.mjs) and the measurements (measure.mjs).
import { chromium } from 'playwright-core';
import { pathToFileURL } from 'node:url';
import { resolve } from 'node:path';

export const CHROMIUM = process.env.HYPERSKIN_CHROMIUM || '/usr/bin/chromium';

/// Launches Chromium. Root needs --no-sandbox; WebGL runs on SwiftShader (no GPU in a headless test machine).
export async function launch() {
  const args = ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-background-networking',
                '--disable-component-update', '--no-first-run', '--disable-dev-shm-usage'];
  if (process.getuid && process.getuid() === 0) args.push('--no-sandbox');
  return chromium.launch({ executablePath: CHROMIUM, headless: true, args });
}

/// Opens the report at `file` in a fresh page of `width` × `height` and waits until it has drawn its first frame.
/// Returns { page, problems, milliseconds }: the console errors, page errors and failed or blocked requests, and
/// the time from the start of the navigation to the first frame drawn.
export async function openReport(browser, file, { width = 1280, height = 760 } = {}) {
  const context = await browser.newContext({ viewport: { width, height }, offline: true });
  const page = await context.newPage();
  const problems = [];
  const url = pathToFileURL(resolve(file)).href;
  await page.route('**/*', (route) => {
    if (route.request().url() === url) return route.continue();
    problems.push('request to ' + route.request().url());
    return route.abort();
  });
  page.on('console', (m) => { if (m.type() === 'error') problems.push('console error: ' + m.text()); });
  page.on('pageerror', (e) => problems.push('page error: ' + e.message));
  page.on('requestfailed', (r) => { if (r.url() === url) problems.push('failed: ' + r.url()); });
  const started = Date.now();
  await page.goto(url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForFunction(() => window.hyperskin && window.hyperskin.ready, null, { timeout: 60000 });
  await page.evaluate(() => new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done))));
  return { page, context, problems, milliseconds: Date.now() - started };
}
