// The replay page in headless Chromium: pages written by the freshly built rmc, their DOM
// checked against the state rmc computes from the same trace, the controls driven by mouse
// and keyboard, names that try to break out rendered as text, and a golden screenshot.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { copyFileSync, existsSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { PNG } from 'pngjs';
import pixelmatch from 'pixelmatch';
import { here, launch, open, out, rmc, scenario } from './lib.mjs';

const CELLS = [
  ['srmc', 'greedy'],
  ['srmc-shared', 'greedy'],
  ['grmc', 'greedy'],
  ['grmc', 'fifo'],
  ['flex', 'greedy'],
];
let browser;

// Writes the trace and the page of one run; returns their paths and the parsed trace.
function simulate(cell, policy, seed = 1, ron = scenario(cell + '.ron')) {
  const base = join(out, `${cell}-${policy}-${seed}`);
  rmc('simulate', ron, '--policy', policy, '--seed', String(seed), '--trace', base + '.jsonl', '--html', base + '.html');
  const lines = readFileSync(base + '.jsonl', 'utf8').trim().split('\n').map((l) => JSON.parse(l));
  return { html: base + '.html', trace: base + '.jsonl', ron, header: lines[0], events: lines.slice(1) };
}

function stateFromRust(run, t) {
  return JSON.parse(rmc('replay', run.trace, '--scenario', run.ron, '--state-at', String(t), '--json'));
}

// Seeks as a user does: the slider's value, then its input event.
async function seekSlider(page, t) {
  await page.evaluate((t) => {
    const s = document.getElementById('slider');
    s.value = String(t);
    s.dispatchEvent(new Event('input', { bubbles: true }));
  }, t);
}

// What the DOM shows: each station's phase (machines), fill (buffers), each robot's phase and
// load, the parts out per type.
async function domState(page) {
  return page.evaluate(() => ({
    clock: document.getElementById('clock').textContent,
    stations: Array.from(document.querySelectorAll('.run:first-of-type .station')).map((g) => ({
      name: g.dataset.station, kind: g.dataset.kind, phase: g.dataset.phase, fill: g.dataset.fill,
      wps: Array.from(g.querySelectorAll('.wp')).filter((c) => c.getAttribute('visibility') === 'visible').map((c) => c.dataset.wp),
    })),
    robots: Array.from(document.querySelectorAll('.run:first-of-type .robot')).map((g) => ({
      name: g.dataset.robot, phase: g.dataset.phase,
      wp: Array.from(g.querySelectorAll('.wp')).filter((c) => c.getAttribute('visibility') === 'visible').map((c) => c.dataset.wp)[0] || null,
    })),
    parts: Array.from(document.querySelectorAll('.run:first-of-type .part')).map((p) => ({ type: p.dataset.type, out: +p.dataset.out })),
  }));
}

// Instants spread over the run: some event times, some between events, the end.
function instants(run, n = 10) {
  const ts = run.events.map((e) => e.t);
  const out = new Set([0, ts[ts.length - 1]]);
  for (let i = 1; i < n; i++) {
    const j = Math.floor((i * (ts.length - 1)) / n);
    out.add(ts[j]);
    if (ts[j + 1] > ts[j] + 1) out.add(Math.floor((ts[j] + ts[j + 1]) / 2));
  }
  return [...out].sort((a, b) => a - b);
}

before(async () => {
  browser = await launch();
});
after(async () => {
  await browser.close();
});

for (const [cell, policy] of CELLS) {
  test(`${cell} under ${policy}: the DOM shows the state rmc computes from the trace`, async () => {
    await checkDom(simulate(cell, policy), `${cell}-${policy}`);
  });
}

test('a run cut by its time limit, robots and machines mid-task, shows the same state', async () => {
  const ron = join(out, 'flex-short.ron');
  const src = readFileSync(scenario('flex.ron'), 'utf8');
  const cut = src.replace('limits: (time: 14400.0,', 'limits: (time: 100.0,');
  assert.notEqual(cut, src);
  writeFileSync(ron, cut);
  const run = simulate('flex-short', 'greedy', 2, ron);
  assert.equal(run.events[run.events.length - 1].reason, 'time_limit');
  await checkDom(run, 'flex-short-greedy');
});

async function checkDom(run, name) {
  {
    const inspect = JSON.parse(rmc('inspect', run.ron, '--json'));
    const { page, errors } = await open(browser.context, run.html);
    assert.equal(await page.locator('.run .robot').count(), inspect.robots.length, 'one marker per robot');
    assert.equal(await page.locator('.run .station').count(), inspect.stations.length);
    for (const t of instants(run)) {
      await seekSlider(page, t);
      const want = stateFromRust(run, t);
      assert.deepEqual(await page.evaluate((t) => window.rmc.state(0, t), t), want, `state at ${t}`);
      const dom = await domState(page);
      assert.equal(dom.clock, (t / 1000).toFixed(3) + ' s');
      for (const m of want.machines) {
        const st = dom.stations.find((s) => s.name === m.name);
        assert.equal(st.phase, m.phase, `${m.name} at ${t}`);
        assert.deepEqual(st.wps, m.wp ? [m.wp] : [], `${m.name}'s workpiece at ${t}`);
      }
      for (const b of want.buffers) {
        const st = dom.stations.find((s) => s.name === b.name);
        assert.equal(+st.fill, b.wps.length, `${b.name} at ${t}`);
      }
      for (const r of want.robots) {
        const dr = dom.robots.find((x) => x.name === r.name);
        assert.equal(dr.phase, r.phase, `${r.name} at ${t}`);
        assert.equal(dr.wp, r.phase === 'loaded' || r.phase === 'placing' ? r.wp : null, `${r.name}'s load at ${t}`);
      }
      assert.deepEqual(dom.parts, want.parts_out.map((p) => ({ type: p.type, out: p.out })));
    }
    // The end: the parts out are the trace's completes.
    await page.keyboard.press('End');
    const dom = await domState(page);
    for (const ty of inspect.types) {
      const completes = run.events.filter((e) => e.ev === 'complete' && e.type === ty.name).length;
      assert.equal(dom.parts.find((p) => p.type === ty.name).out, completes, ty.name);
    }
    const end = run.events[run.events.length - 1];
    assert.equal(end.ev, 'episode_end');
    assert.equal(await page.locator('.run .reason').getAttribute('data-reason'), end.reason);
    await page.screenshot({ path: join(out, `${name}.png`), fullPage: true });
    assert.deepEqual(errors, []);
    await page.close();
  }
}

test('controls: play, pause, seek, step by event and by decision, keyboard', async () => {
  const run = simulate('srmc', 'greedy');
  const times = [...new Set(run.events.map((e) => e.t))];
  const decisions = [...new Set(run.events.filter((e) => e.ev === 'decide').map((e) => e.t))];
  const { page, errors } = await open(browser.context, run.html);
  const now = () => page.evaluate(() => window.rmc.time());

  await page.selectOption('#speed', '1000');
  await page.click('#play');
  await page.waitForFunction(() => window.rmc.time() > 5000);
  assert.equal(await page.textContent('#play'), 'pause');
  await page.click('#play');
  const paused = await now();
  await page.waitForTimeout(200);
  assert.equal(await now(), paused, 'paused time stands still');
  assert.ok(paused > 5000);

  await seekSlider(page, 100000);
  assert.equal(await now(), 100000);
  await page.click('#next-event');
  assert.equal(await now(), times.find((t) => t > 100000));
  await page.click('#prev-event');
  assert.equal(await now(), [...times].reverse().find((t) => t < times.find((t) => t > 100000)));
  await seekSlider(page, 100000);
  await page.click('#next-decision');
  assert.equal(await now(), decisions.find((t) => t > 100000));
  await page.click('#prev-decision');
  const back = await now();
  assert.equal(back, [...decisions].reverse().find((t) => t < decisions.find((t) => t > 100000)));

  await page.locator('body').click({ position: { x: 5, y: 5 } });
  await page.keyboard.press('Home');
  assert.equal(await now(), 0);
  await page.keyboard.press('ArrowRight');
  assert.equal(await now(), times.find((t) => t > 0));
  await page.keyboard.press('Shift+ArrowRight');
  assert.equal(await now(), decisions.find((t) => t > times.find((t) => t > 0)));
  await page.keyboard.press('End');
  assert.equal(await now(), run.events[run.events.length - 1].t);
  await page.keyboard.press('Home');
  await page.keyboard.press('+');
  assert.equal(await page.inputValue('#speed'), '1000', 'one step up from ×300 after the earlier choice of ×1000 stays at the top');
  await page.keyboard.press('-');
  assert.equal(await page.inputValue('#speed'), '300');
  await page.keyboard.press(' ');
  await page.waitForFunction(() => window.rmc.time() > 0);
  await page.keyboard.press(' ');
  assert.equal(await page.textContent('#play'), 'play');

  // Clicking a station lists its history; clicking a workpiece follows it.
  await seekSlider(page, 300000);
  await page.locator('.run .station[data-station="M2"] .body').click({ position: { x: 3, y: 3 } });
  assert.equal(await page.textContent('#details-title'), 'station M2 (machine)');
  const m2 = run.events.filter((e) => e.station === 'M2').length;
  assert.equal(await page.locator('#details-list li').count(), m2);
  const dot = page.locator('.run .station[data-station="M2"] .wp');
  const wp = await dot.getAttribute('data-wp');
  assert.ok(wp, 'M2 holds a workpiece at 300 s');
  await dot.click();
  assert.equal(await page.textContent('#details-title'), 'workpiece ' + wp);
  const mine = run.events.filter((e) => e.wp === wp).length;
  assert.equal(await page.locator('#details-list li').count(), mine);
  assert.ok((await page.locator('.run .station.on-route').count()) >= 4, 'its route is highlighted');
  // A listed event seeks to its instant.
  await page.locator('#details-list li').nth(2).click();
  assert.equal(await now(), run.events.filter((e) => e.wp === wp)[2].t);
  assert.deepEqual(errors, []);
  await page.close();
});

test('a deadlock is shown plainly, with the stations and workpieces of its cycle', async () => {
  const run = simulate('grmc', 'fifo');
  const { page, errors } = await open(browser.context, run.html);
  await page.keyboard.press('End');
  assert.match(await page.textContent('.deadlock-note'), /^deadlock at 163\.523 s: M1, M2, MB1, MB2 hold /);
  const dead = await page.locator('.run .station.in-deadlock').evaluateAll((gs) => gs.map((g) => g.dataset.station));
  assert.deepEqual(dead, ['M1', 'M2', 'MB1', 'MB2']);
  assert.ok((await page.locator('.run .wp.in-deadlock').count()) >= 4);
  // Before the end nothing is marked.
  await page.keyboard.press('Home');
  assert.equal(await page.locator('.run .station.in-deadlock').count(), 0);
  assert.deepEqual(errors, []);
  await page.close();
});

test('a name that tries to close the script renders as text and runs nothing', async () => {
  const evil = '</script><script>alert(1)</script>';
  const ron = join(out, 'evil.ron');
  writeFileSync(ron, readFileSync(scenario('srmc.ron'), 'utf8').replaceAll('"M1"', JSON.stringify(evil)));
  const run = simulate('evil', 'greedy', 1, ron);
  const raw = readFileSync(run.html, 'utf8');
  assert.ok(!raw.includes(evil), 'the name is escaped in the file');
  const { page, errors } = await open(browser.context, run.html);
  assert.equal(await page.locator('script').count(), 2, 'only the data and the code');
  const labels = await page.locator('.run .station text').allTextContents();
  assert.ok(labels.includes(evil), 'the name is shown as text');
  await seekSlider(page, 300000);
  const st = await page.locator('.run .station[data-kind="machine"]').first().getAttribute('data-station');
  assert.equal(st, evil);
  await page.locator('.run .station[data-kind="machine"] .body').first().click({ position: { x: 3, y: 3 } });
  assert.equal(await page.textContent('#details-title'), `station ${evil} (machine)`);
  assert.deepEqual(errors, [], 'no dialog, no error');
  await page.close();
});

test('a saved trace replays to the same page state as the run that wrote it', async () => {
  const run = simulate('grmc', 'greedy', 4);
  const replayed = join(out, 'grmc-replayed.html');
  rmc('replay', run.trace, '--scenario', run.ron, '--html', replayed);
  const a = await open(browser.context, run.html);
  const b = await open(browser.context, replayed);
  for (const t of instants(run, 6)) {
    const [sa, sb] = await Promise.all([a.page, b.page].map((p) => p.evaluate((t) => window.rmc.state(0, t), t)));
    assert.deepEqual(sb, sa, `state at ${t}`);
  }
  assert.deepEqual([...a.errors, ...b.errors], []);
  await a.page.close();
  await b.page.close();
});

test('rmc compare: two traces in lock-step with their makespans and parts-out curves', async () => {
  const fifo = simulate('srmc-shared', 'fifo');
  const greedy = simulate('srmc-shared', 'greedy');
  const html = join(out, 'compare.html');
  rmc('compare', fifo.trace, greedy.trace, '--scenario', fifo.ron, '--html', html);
  const { page, errors } = await open(browser.context, html);
  assert.equal(await page.locator('.run').count(), 2);
  const makespans = await page.locator('.run .makespan').allTextContents();
  const ends = [fifo, greedy].map((r) => r.events[r.events.length - 1]);
  assert.deepEqual(makespans, ends.map((e) => 'makespan ' + (e.makespan / 1000).toFixed(3) + ' s'));
  assert.equal(await page.locator('#compare').isVisible(), true);
  assert.equal(await page.locator('#curves path').count(), 2 * 2, 'one curve per run and type');
  await seekSlider(page, 200000);
  const states = await page.evaluate(() => [window.rmc.state(0, 200000), window.rmc.state(1, 200000)]);
  assert.deepEqual(states[0], stateFromRust(fifo, 200000));
  assert.deepEqual(states[1], stateFromRust(greedy, 200000));
  const cursors = await page.locator('.run .cursor').evaluateAll((cs) => cs.map((c) => c.style.transform));
  assert.equal(cursors[0], cursors[1], 'one clock for both');
  await page.screenshot({ path: join(out, 'compare.png'), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});

test('golden screenshot: the sRMC under greedy at 300 s', async () => {
  const run = simulate('srmc', 'greedy');
  const { page, errors } = await open(browser.context, run.html);
  await seekSlider(page, 300000);
  const shot = join(out, 'srmc-300s.png');
  await page.screenshot({ path: shot, clip: { x: 0, y: 0, width: 1400, height: 900 } });
  const golden = join(here, 'golden', 'srmc-300s.png');
  if (process.env.UPDATE_GOLDEN === '1' || !existsSync(golden)) {
    assert.equal(process.env.CI, undefined, 'CI compares with a committed golden, never writes one');
    copyFileSync(shot, golden);
  }
  const a = PNG.sync.read(readFileSync(golden));
  const b = PNG.sync.read(readFileSync(shot));
  assert.deepEqual([b.width, b.height], [a.width, a.height]);
  const diff = new PNG({ width: a.width, height: a.height });
  const bad = pixelmatch(a.data, b.data, diff.data, a.width, a.height, { threshold: 0.2 });
  writeFileSync(join(out, 'srmc-300s-diff.png'), PNG.sync.write(diff));
  const share = bad / (a.width * a.height);
  assert.ok(share < 0.01, `${(100 * share).toFixed(2)}% of the pixels differ from the golden (see out/srmc-300s-diff.png)`);
  assert.deepEqual(errors, []);
  await page.close();
});
