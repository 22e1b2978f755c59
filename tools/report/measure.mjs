// Measures a hyperskin report in Debian's Chromium (headless, offline; browser.mjs): its size, and the time from the
// start of the navigation to the first frame drawn (median of --runs fresh pages), and optionally saves a screenshot.
//
//   node measure.mjs REPORT.html [--runs 5] [--screenshot OUT.png] [--frame K] [--colour MODE] [--size 1280x760]
//
// scripts/report-screenshot.sh makes the README's screenshot with it.
import { statSync } from 'node:fs';
import { launch, openReport } from './browser.mjs';

const args = process.argv.slice(2);
const file = args[0];
const option = (name, fallback) => {
  const k = args.indexOf(name);
  return k >= 0 && k + 1 < args.length ? args[k + 1] : fallback;
};
if (!file || file.startsWith('--')) {
  console.error('usage: node measure.mjs REPORT.html [--runs 5] [--screenshot OUT.png] [--frame K] [--colour MODE] [--size WxH]');
  process.exit(2);
}
const runs = Number(option('--runs', '5'));
const [width, height] = option('--size', '1280x760').split('x').map(Number);
const browser = await launch();
const times = [];
try {
  for (let r = 0; r < runs; ++r) {
    const { page, context, problems, milliseconds } = await openReport(browser, file, { width, height });
    if (problems.length) throw new Error(file + ': ' + problems.join('; '));
    times.push(milliseconds);
    if (r === runs - 1 && option('--screenshot')) {
      await page.evaluate(([frame, colour]) => {
        if (colour) { document.getElementById('colour').value = colour; document.getElementById('colour').dispatchEvent(new Event('change')); }
        window.hyperskin.setFrame(Number(frame));
      }, [option('--frame', '0'), option('--colour', '')]);
      await page.screenshot({ path: option('--screenshot') });
    }
    await context.close();
  }
} finally {
  await browser.close();
}
times.sort((a, b) => a - b);
console.log(JSON.stringify({ file, megabytes: +(statSync(file).size / 1e6).toFixed(2), runs,
                             first_frame_ms_median: times[Math.floor(runs / 2)], first_frame_ms: times }));
