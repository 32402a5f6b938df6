// Shared by the browser tests and the measuring script: the rmc binary, headless Chromium,
// and a page loaded from a file with its console errors collected.
import { execFileSync } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';
import { chromium } from 'playwright-core';

export const here = dirname(fileURLToPath(import.meta.url));
export const root = resolve(here, '..', '..');
export const out = join(here, 'out');
mkdirSync(out, { recursive: true });

// The binary under test: RMC_BIN (set by .ci/run), else the release build of this checkout.
export const rmcBin = process.env.RMC_BIN || join(root, 'target', 'release', 'rmc');

export function rmc(...args) {
  return execFileSync(rmcBin, args, { cwd: root, encoding: 'utf8', maxBuffer: 1 << 30 });
}

export function scenario(name) {
  return join(root, 'scenarios', name);
}

const ARGS = [
  '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
];

// A fresh Chromium with its own profile directory; close() removes the profile.
export async function launch() {
  const profile = mkdtempSync(join(tmpdir(), 'rmc-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ARGS,
    viewport: { width: 1400, height: 1000 },
  });
  return {
    context,
    async close() {
      await context.close();
      rmSync(profile, { recursive: true, force: true });
    },
  };
}

// Opens `file` in a new tab; `errors` collects console errors, page errors, dialogs and any
// request that leaves the file.
export async function open(context, file) {
  const page = await context.newPage();
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('pageerror', (e) => errors.push('page error: ' + e.message));
  page.on('dialog', async (d) => { errors.push('dialog: ' + d.message()); await d.dismiss(); });
  page.on('request', (r) => { if (!r.url().startsWith('file:')) errors.push('request: ' + r.url()); });
  await page.goto(pathToFileURL(file).href);
  await page.waitForSelector('body[data-ready="1"]');
  return { page, errors };
}
