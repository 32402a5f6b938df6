// Measures the replay page in headless Chromium: file size, load time (navigation until the
// page is drawn), seek time, and render time per frame while playing at ×1000. Not a test:
// numbers for BENCHMARKS.md. Usage: node measure.mjs  (after a release build)
import { statSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { launch, out, rmc, scenario } from './lib.mjs';

// flex with its limits raised so that 1,120 workpieces of each type finish: about 100,000 events.
const big = join(out, 'flex-big.ron');
writeFileSync(big, readFileSync(scenario('flex.ron'), 'utf8')
  .replace('limits: (time: 14400.0, decisions: 200000)', 'limits: (time: 1000000.0, decisions: 10000000)'));
const cases = [
  ['grmc greedy (largest shipped trace)', scenario('grmc.ron'), ['--policy', 'greedy']],
  ['flex greedy --target 1120, limits raised', big, ['--policy', 'greedy', '--target', '1120']],
];
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const pct = (xs, p) => [...xs].sort((a, b) => a - b)[Math.min(xs.length - 1, Math.floor(xs.length * p))];

const browser = await launch();
const rows = [];
for (const [name, ron, args] of cases) {
  const base = join(out, 'measure-' + ron.split('/').pop().replace('.ron', ''));
  rmc('simulate', ron, ...args, '--trace', base + '.jsonl', '--html', base + '.html');
  const lines = readFileSync(base + '.jsonl', 'utf8').trim().split('\n').length - 1;
  const loads = [];
  let page;
  for (let i = 0; i < 3; i++) {
    if (page) await page.close();
    page = await browser.context.newPage();
    const t0 = performance.now();
    await page.goto(pathToFileURL(base + '.html').href);
    await page.waitForSelector('body[data-ready="1"]');
    loads.push(performance.now() - t0);
  }
  const seek = await page.evaluate(() => {
    const n = 200, end = window.rmc.end;
    const t0 = performance.now();
    for (let i = 0; i < n; i++) window.rmc.seek(Math.floor((end * ((i * 7919) % n)) / n));
    return (performance.now() - t0) / n;
  });
  const play = await page.evaluate(async () => {
    window.rmc.seek(0);
    window.rmc.setSpeed(1000);
    const gaps = [];
    let last = performance.now();
    let on = true;
    const tick = (now) => { gaps.push(now - last); last = now; if (on) requestAnimationFrame(tick); };
    requestAnimationFrame(tick);
    window.rmc.play();
    await new Promise((r) => setTimeout(r, 4000));
    on = false;
    window.rmc.pause();
    return { render: window.rmc.frames(), gaps: gaps.slice(5) };
  });
  rows.push({
    name, lines,
    mib: statSync(base + '.html').size / 2 ** 20,
    trace_mib: statSync(base + '.jsonl').size / 2 ** 20,
    load_ms: median(loads),
    seek_ms: seek,
    render_ms: median(play.render), render_p95: pct(play.render, 0.95),
    frame_ms: median(play.gaps), frame_p95: pct(play.gaps, 0.95),
  });
  await page.close();
}
await browser.close();
console.log('| trace | events | trace file | page | load (median of 3) | seek | render / frame (median, p95) | frame interval (median, p95) |');
console.log('| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |');
for (const r of rows) {
  console.log(`| ${r.name} | ${r.lines} | ${r.trace_mib.toFixed(2)} MiB | ${r.mib.toFixed(2)} MiB | ${r.load_ms.toFixed(0)} ms | ${r.seek_ms.toFixed(2)} ms | ${r.render_ms.toFixed(2)} ms, ${r.render_p95.toFixed(2)} ms | ${r.frame_ms.toFixed(1)} ms, ${r.frame_p95.toFixed(1)} ms |`);
}
