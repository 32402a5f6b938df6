// The replay page in stock Firefox (Debian's firefox-esr), which playwright cannot drive: a page
// written by the freshly built rmc, opened from disk with Firefox's own headless screenshot,
// and the PNG checked for the cell drawing, the robots, the stations and the Gantt's colours.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { PNG } from 'pngjs';
import { out, rmc, scenario } from './lib.mjs';

const FIREFOX = process.env.FIREFOX || '/usr/bin/firefox-esr';
const W = 1280, H = 900;

// Firefox's screenshot of `url` in a fresh profile, decoded. (On its error page for a missing
// file, firefox-esr 153 never takes the shot; hence the timeout.)
function shoot(url, name) {
  const profile = mkdtempSync(join(tmpdir(), 'rmc-firefox-'));
  const png = join(out, name + '.png');
  rmSync(png, { force: true });
  try {
    execFileSync(FIREFOX, ['--headless', '--no-remote', '--profile', profile, '--screenshot', png, `--window-size=${W},${H}`, url],
      { stdio: ['ignore', 'ignore', 'pipe'], timeout: 60000, env: { ...process.env, MOZ_CRASHREPORTER_DISABLE: '1' } });
  } finally {
    rmSync(profile, { recursive: true, force: true });
  }
  assert.ok(existsSync(png), 'firefox wrote no screenshot');
  return PNG.sync.read(readFileSync(png));
}

const rgb = (hex) => [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16));
const near = (d, i, [r, g, b], tol = 6) =>
  Math.abs(d[i] - r) <= tol && Math.abs(d[i + 1] - g) <= tol && Math.abs(d[i + 2] - b) <= tol;

// The cell view is the box of the rows and columns mostly in the SVG's background colour; what
// is drawn in it, and how many pixels of each colour asked for the shot holds.
function look(png, colours) {
  const { width, height, data } = png;
  const bg = rgb('#fcfcfc');
  const rows = new Array(height).fill(0), cols = new Array(width).fill(0);
  let bgCount = 0;
  for (let y = 0; y < height; y++) for (let x = 0; x < width; x++) {
    if (!near(data, 4 * (y * width + x), bg, 0)) continue;
    bgCount++; rows[y]++; cols[x]++;
  }
  const span = (a, min) => [a.findIndex((n) => n > min), a.findLastIndex((n) => n > min)];
  const [y0, y1] = span(rows, width / 4), [x0, x1] = span(cols, height / 4);
  const box = x0 < 0 || y0 < 0 ? 0 : (x1 - x0 + 1) * (y1 - y0 + 1);
  const counts = Object.fromEntries(Object.keys(colours).map((k) => [k, 0]));
  let drawn = 0;
  for (let y = 0; y < height; y++) for (let x = 0; x < width; x++) {
    const i = 4 * (y * width + x);
    const inCell = box > 0 && x >= x0 && x <= x1 && y >= y0 && y <= y1;
    if (inCell && !near(data, i, bg, 0)) drawn++;
    for (const [k, c] of Object.entries(colours)) if (near(data, i, c.rgb) && (!c.inCell || inCell)) counts[k]++;
  }
  return { box: [x0, y0, x1, y1], cellShare: box / (width * height), bgShare: bgCount / (width * height), drawnShare: box ? drawn / box : 0, counts };
}

// The srmc page's colours: its two workpiece types (Gantt bars, links), robots, sources and
// starved machines (at 0 s, where the page opens), and the red time cursor.
function colours(html) {
  const pal = JSON.parse(readFileSync(html, 'utf8').match(/"palette":(\[[^\]]*\])/)[1]);
  return {
    type0: { rgb: rgb(pal[0]) }, type1: { rgb: rgb(pal[1]) },
    robot: { rgb: rgb('#333333'), inCell: true }, source: { rgb: rgb('#e8eefc'), inCell: true },
    starved: { rgb: rgb('#f4f4f4'), inCell: true }, cursor: { rgb: rgb('#cc0000') },
  };
}

function assertDrawn(seen) {
  assert.ok(seen.cellShare > 0.2, `the cell view covers ${(100 * seen.cellShare).toFixed(1)}% of the window`);
  assert.ok(seen.bgShare > 0.15, `${(100 * seen.bgShare).toFixed(1)}% of the window is the cell's background`);
  assert.ok(seen.drawnShare > 0.02, `${(100 * seen.drawnShare).toFixed(2)}% of the cell view is drawn`);
  const want = { type0: 2000, type1: 2000, robot: 300, source: 1000, starved: 3000, cursor: 100 };
  for (const [k, n] of Object.entries(want)) assert.ok(seen.counts[k] >= n, `${seen.counts[k]} pixels of ${k}, want ${n}`);
}

test('firefox-esr opens the srmc page from disk and draws its cell and Gantt', () => {
  const html = join(out, 'firefox-srmc.html');
  rmc('simulate', scenario('srmc.ron'), '--policy', 'greedy', '--seed', '1', '--html', html);
  const seen = look(shoot(pathToFileURL(html).href, 'firefox-srmc'), colours(html));
  console.log('firefox srmc:', JSON.stringify(seen));
  assertDrawn(seen);
});

test('the same check fails on the page with its data broken, where the script draws nothing', () => {
  const html = join(out, 'firefox-srmc.html');
  const broken = join(out, 'firefox-broken.html');
  const src = readFileSync(html, 'utf8');
  const bad = src.replace('"palette":[', '"palette":[,');
  assert.notEqual(bad, src);
  writeFileSync(broken, bad);
  const seen = look(shoot(pathToFileURL(broken).href, 'firefox-broken'), colours(html));
  console.log('firefox broken:', JSON.stringify(seen));
  assert.throws(() => assertDrawn(seen));
});
