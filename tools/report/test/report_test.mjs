// The HTML report in a real browser (Debian's Chromium, headless, network cut off): makes a rig of hyperskin's
// built-in example with `fit --report --write-poses`, opens the report from its file:// URL and checks that
//   - nothing fails: no console error, page error, or request beyond the file itself;
//   - the canvas shows the mesh (not blank) and changes when the frame slider moves, in every colour mode;
//   - the page's own reconstruction equals the rig's (the poses fit wrote), its input equals the input, and its
//     errors are their distances, within the quantisation the page's data uses;
// and saves a screenshot.
//
//   node test/report_test.mjs HYPERSKIN_BINARY WORK_DIR
import { execFileSync } from 'node:child_process';
import { readFileSync, rmSync, mkdirSync, readdirSync } from 'node:fs';
import { join } from 'node:path';
import { existsSync } from 'node:fs';
import { launch, openReport, CHROMIUM } from '../browser.mjs';

const [hyperskin, work] = process.argv.slice(2);
if (!hyperskin || !work) throw new Error('usage: node report_test.mjs HYPERSKIN_BINARY WORK_DIR');
if (!existsSync(CHROMIUM)) {
  console.log(`skipped: no Chromium at ${CHROMIUM} (scripts/install-deps.sh installs Debian's)`);
  process.exit(77);
}
rmSync(work, { recursive: true, force: true });
mkdirSync(work, { recursive: true });
const run = (...args) => execFileSync(hyperskin, args, { stdio: ['ignore', 'inherit', 'inherit'] });
run('example', join(work, 'tube'), '-q');
run('fit', join(work, 'tube/poses'), '--rest', join(work, 'tube/rest.obj'), '-H', '4', '-o', join(work, 'rig'),
    '--report', '--write-poses', '-q');

function readObjVertices(file) {
  const out = [];
  for (const line of readFileSync(file, 'utf8').split('\n'))
    if (line.startsWith('v ')) out.push(...line.trim().split(/\s+/).slice(1, 4).map(Number));
  return out;
}

let failures = 0;
function check(ok, what) {
  console.log((ok ? 'ok    ' : 'FAIL  ') + what);
  if (!ok) failures++;
}

const browser = await launch();
try {
  const { page, problems, milliseconds } = await openReport(browser, join(work, 'rig/report.html'));
  console.log(`report drawn ${milliseconds} ms after the navigation started`);

  // The view's pixels: how many differ from the background, and a copy to compare frames with.
  const pixels = () => page.evaluate(() => {
    window.hyperskin.render();
    const view = document.getElementById('view');
    const copy = document.createElement('canvas');
    copy.width = view.width, copy.height = view.height;
    const g = copy.getContext('2d');
    g.drawImage(view, 0, 0);
    const rgba = g.getImageData(0, 0, copy.width, copy.height).data;
    let covered = 0;
    for (let k = 0; k < rgba.length; k += 4)
      if (Math.abs(rgba[k] - 0xf4) + Math.abs(rgba[k + 1] - 0xf4) + Math.abs(rgba[k + 2] - 0xf2) > 24) covered++;
    return { covered: covered / (rgba.length / 4), rgba: Array.from(rgba.filter((_, k) => k % 16 === 0)) };
  });
  const changed = (a, b) => a.rgba.filter((v, k) => Math.abs(v - b.rgba[k]) > 8).length / a.rgba.length;

  const frames = await page.evaluate(() => window.hyperskin.frames);
  await page.locator('#frame').fill('0');
  const first = await pixels();
  check(first.covered > 0.01, `the mesh covers ${(100 * first.covered).toFixed(1)} % of the view (more than 1 %)`);
  await page.locator('#frame').fill(String(Math.floor(frames / 2)));
  const middle = await pixels();
  check(changed(first, middle) > 0.002,
        `moving the slider to frame ${Math.floor(frames / 2)} changes ${(100 * changed(first, middle)).toFixed(2)} % of the view`);
  for (const mode of ['none', 'max-error', 'handles', 'handle', 'error']) {
    await page.selectOption('#colour', mode);
    if (mode === 'handle') await page.selectOption('#handle', '1');
    const view = await pixels();
    check(view.covered > 0.01, `colour mode "${mode}" draws the mesh`);
  }
  await page.selectOption('#layout', 'overlay');
  check((await pixels()).covered > 0.005, 'the overlaid view draws the mesh');
  await page.selectOption('#layout', 'side');
  await page.selectOption('#up', 'z');
  check((await pixels()).covered > 0.005, 'with z up the view still shows the mesh');
  await page.selectOption('#up', 'y');

  // The data behind the picture, against the files hyperskin wrote.
  const names = await page.evaluate(() => window.hyperskin.poseNames);
  const diagonal = await page.evaluate(() => window.hyperskin.diagonal);
  const errorStep = await page.evaluate(() => window.hyperskin.errorStep);
  const inputFiles = readdirSync(join(work, 'tube/poses')).filter((f) => f.endsWith('.obj'));
  check(names.length === frames && inputFiles.length === frames, `${frames} frames, one per input pose`);
  let worstRig = 0, worstInput = 0, worstError = 0;
  for (let p = 0; p < frames; ++p) {
    const [page_rig, page_input, page_error] = await page.evaluate(
        (p) => [window.hyperskin.reconstruction(p), window.hyperskin.input(p), window.hyperskin.error(p)].map((a) => Array.from(a)), p);
    const rig = readObjVertices(join(work, 'rig/poses', names[p] + '.obj'));
    const input = readObjVertices(join(work, 'tube/poses', names[p] + '.obj'));
    if (rig.length !== page_rig.length || input.length !== page_input.length) throw new Error('vertex counts differ');
    for (let k = 0; k < rig.length; ++k) {
      worstRig = Math.max(worstRig, Math.abs(rig[k] - page_rig[k]));
      worstInput = Math.max(worstInput, Math.abs(input[k] - page_input[k]));
    }
    for (let i = 0; i < page_error.length; ++i) {
      const d = Math.hypot(input[3 * i] - rig[3 * i], input[3 * i + 1] - rig[3 * i + 1], input[3 * i + 2] - rig[3 * i + 2]);
      worstError = Math.max(worstError, Math.abs(d - page_error[i]));
    }
  }
  check(worstRig / diagonal < 1e-5, `the page's reconstruction is within ${(worstRig / diagonal).toExponential(2)} of the diagonal of the rig's (below 1e-5)`);
  check(worstInput / diagonal < 2e-5, `the page's input is within ${(worstInput / diagonal).toExponential(2)} of the diagonal of the input (below 2e-5)`);
  check(worstError <= errorStep + 1e-6 * diagonal, `the page's errors are within ${worstError.toExponential(2)} of the distances (quantisation step ${errorStep.toExponential(2)})`);

  await page.screenshot({ path: join(work, 'report.png') });
  console.log('screenshot: ' + join(work, 'report.png'));
  check(problems.length === 0, 'no console errors, page errors or requests beyond the file' +
        (problems.length ? ': ' + problems.join('; ') : ''));
} finally {
  await browser.close();
}
if (failures > 0) {
  console.log(`${failures} check(s) failed`);
  process.exit(1);
}
