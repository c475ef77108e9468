// The dashboard in a real browser (Debian's chromium, driven by playwright-core) against a
// real daemon on the simulated rig. Screenshots of each view go to target/dashboard/.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, writeFileSync, mkdirSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const ROOT = resolve(import.meta.dirname, '..', '..');
const BIN = process.env.BIAX_BIN || join(ROOT, 'target', 'debug', 'biax');
const SHOTS = join(ROOT, 'target', 'dashboard');
const OPERATOR = 'dash-operator-token-0000001';
const VIEWER = 'dash-viewer-token-00000001';
const OTHER = 'dash-operator-token-0000002';
let daemon, base, browser;

const SHORT = {
  metadata: { name: 'dashboard test', tags: ['dashboard'] },
  specimen: {
    powder: 'carbonyl iron powder, median 1.94 µm', mass_kg: 1.35, particle_density_kg_per_m3: 7800, median_diameter_m: 1.94e-6,
    preparation: { sieving: { mesh_m: 0.0005, method: 'by hand' }, precompaction_z: { kind: 'none' }, grease: true, membranes: true },
  },
  steps: [
    { label: 'approach', approach: { plates: ['x_minus', 'x_plus'], speed_m_per_s: 0.002, contact_force_n: 2.0 } },
    { label: 'compact', sample_rate_hz: 50, compact: { axis: 'x', drive: { mode: 'velocity', speed_m_per_s: 0.004 } }, until: { time_s: 2.0 } },
    { label: 'open', move: { positions_m: { x_minus: -0.065, x_plus: 0.065 }, speed_m_per_s: 0.002 } },
  ],
};

async function apiCall(method, path, token, body) {
  const r = await fetch(base + path, {
    method,
    headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  return { status: r.status, body: await r.json().catch(() => null) };
}

async function waitFor(fn, timeoutMs, what) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > timeoutMs) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

async function waitRunEnd(id) {
  return waitFor(async () => {
    const r = await apiCall('GET', `/api/v1/runs/${id}`, VIEWER);
    return ['done', 'aborted', 'faulted'].includes(r.body.state) ? r.body : null;
  }, 60000, `run ${id} to end`);
}

async function openPage(token, at = base) {
  const page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(`${at}/?token=${token}`);
  await page.waitForFunction(() => window.biax && window.biax.state.last !== null, null, { timeout: 15000 });
  return { page, errors };
}

// A daemon with the test's tokens; resolves to its process and base URL once it listens.
async function startDaemon(extraArgs = []) {
  const dir = mkdtempSync(join(tmpdir(), 'biax-dash-'));
  const cfg = join(dir, 'biax.toml');
  writeFileSync(cfg, `listen = "127.0.0.1:0"\ndata_dir = "${join(dir, 'data')}"\n` +
    `[[tokens]]\nname = "olga"\ntoken = "${OPERATOR}"\nrole = "operator"\n` +
    `[[tokens]]\nname = "vera"\ntoken = "${VIEWER}"\nrole = "viewer"\n` +
    `[[tokens]]\nname = "otto"\ntoken = "${OTHER}"\nrole = "operator"\n`);
  const proc = spawn(BIN, ['serve', '--config', cfg, ...extraArgs], { stdio: ['ignore', 'ignore', 'pipe'], env: { ...process.env, RUST_LOG: 'warn' } });
  const url = await new Promise((res, rej) => {
    let buf = '';
    proc.stderr.on('data', (d) => {
      buf += d;
      const m = buf.match(/on http:\/\/([0-9.:]+)\//);
      if (m) res(`http://${m[1]}`);
    });
    proc.on('exit', (c) => rej(new Error(`daemon exited ${c}: ${buf}`)));
    setTimeout(() => rej(new Error(`daemon did not start: ${buf}`)), 30000);
  });
  return { proc, url, dir };
}

before(async () => {
  mkdirSync(SHOTS, { recursive: true });
  ({ proc: daemon, url: base } = await startDaemon());
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: ['--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update', '--no-first-run', '--disable-sync', '--disable-quic'],
  });
});

after(async () => {
  if (browser) await browser.close();
  if (daemon) daemon.kill('SIGTERM');
});

test('the live view loads with no console errors and its numbers change', async () => {
  const { page, errors } = await openPage(OPERATOR);
  const seq1 = await page.textContent('#seq');
  await page.waitForFunction((s) => document.querySelector('#seq').textContent !== s, seq1, { timeout: 5000 });
  assert.match(await page.textContent('#lx'), /^1[23]\d\.\d\d$/);
  assert.equal(await page.isVisible('#estop'), true);
  // The simulator has no Modbus links to show.
  await page.waitForTimeout(1200);
  assert.equal(await page.isVisible('#links'), false);
  await page.screenshot({ path: join(SHOTS, 'live.png'), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});

test('a compaction started from the form grows the charts; pause, resume and abort show', async () => {
  const { page, errors } = await openPage(OPERATOR);
  await page.click('[data-view=control]');
  await page.click('#take');
  await page.waitForFunction(() => document.querySelector('#holder').textContent.startsWith('olga'), null, { timeout: 5000 });
  const long = structuredClone(SHORT);
  long.steps[1].until.time_s = 30;
  await page.click('#view-control details summary');
  await page.fill('#protojson', JSON.stringify(long));
  await page.dispatchEvent('#protojson', 'change');
  // The generated form shows the required specimen fields.
  assert.equal(await page.inputValue('[data-path="specimen.mass_kg"]'), '1.35');
  // The dry run takes seconds: the button is disabled and says so until it answers (seen by
  // an observer, however fast this one is).
  await page.evaluate(() => {
    const btn = document.querySelector('#dryrun');
    new MutationObserver(() => {
      const note = document.querySelector('.note[data-for="dryrun"]');
      if (btn.disabled && note && note.textContent.includes('running dry run')) window.__sawBusy = true;
    }).observe(document.body, { subtree: true, childList: true, attributes: true, characterData: true });
  });
  await page.click('#dryrun');
  await page.waitForFunction(() => document.querySelector('.note[data-for="dryrun"]').textContent.includes('predicted duration'), null, { timeout: 20000 })
    .catch(async (e) => { throw new Error(`dry run: ${await page.textContent('.note[data-for="dryrun"]')} (${e.message})`); });
  assert.equal(await page.isDisabled('#dryrun'), false);
  assert.equal(await page.evaluate(() => window.__sawBusy), true, 'no busy state while the dry run ran');
  await page.screenshot({ path: join(SHOTS, 'control.png'), fullPage: true });
  await page.click('#start');
  await page.waitForFunction(() => document.querySelector('.note[data-for="start"]').textContent.includes('created'), null, { timeout: 5000 });
  await page.click('[data-view=live]');
  const n0 = await page.evaluate(() => window.biax.state.live.sxe.length);
  await page.waitForFunction((n) => window.biax.state.live.sxe.length > n + 10, n0, { timeout: 20000 });
  await page.waitForFunction(() => document.querySelector('#runstate').textContent.includes('running'), null, { timeout: 10000 });
  await page.screenshot({ path: join(SHOTS, 'live-running.png'), fullPage: true });
  await page.click('[data-view=control]');
  await page.click('#pause');
  await page.waitForFunction(() => document.querySelector('#runstate').textContent.includes('paused'), null, { timeout: 5000 });
  // Why it waits, beside the Resume button (on the real rig: "fill the box …, then press Resume").
  await page.locator('#view-control .paused-state').getByText(/Run \d+ is paused: paused by/).waitFor({ timeout: 5000 });
  await page.click('#resume');
  await page.waitForFunction(() => document.querySelector('#runstate').textContent.includes('running'), null, { timeout: 5000 });
  await page.locator('#view-control .paused-state').waitFor({ state: 'hidden', timeout: 5000 });
  await page.click('#abort');
  await page.waitForFunction(() => /aborted|no run/.test(document.querySelector('#runstate').textContent), null, { timeout: 10000 });
  assert.deepEqual(errors, []);
  await page.close();
});

async function xPlus() {
  return (await apiCall('GET', '/api/v1/rig', VIEWER)).body.sample.axes[1].position_m;
}

async function assertStill() {
  await new Promise((r) => setTimeout(r, 300));
  const a = await xPlus();
  await new Promise((r) => setTimeout(r, 500));
  assert.ok(Math.abs((await xPlus()) - a) < 2e-6, 'a plate still moves after the e-stop');
}

test('e-stop by button and by the Escape key stops the rig', async () => {
  const { page } = await openPage(OPERATOR);
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  const jog = { plate: 'x_plus', velocity_m_per_s: -0.001, duration_s: 5 };
  assert.equal((await apiCall('POST', '/api/v1/rig/jog', OPERATOR, jog)).status, 200);
  await new Promise((r) => setTimeout(r, 300));
  await page.click('#estop');
  await waitFor(async () => (await apiCall('GET', '/api/v1/rig', VIEWER)).body.estopped, 5000, 'e-stop by button');
  await assertStill();
  await page.waitForFunction(() => document.querySelector('#supervisor').textContent.includes('E-STOPPED'), null, { timeout: 5000 });
  await page.screenshot({ path: join(SHOTS, 'estopped.png') });
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  assert.equal((await apiCall('POST', '/api/v1/rig/reset', OPERATOR)).status, 200);
  await waitFor(async () => !(await apiCall('GET', '/api/v1/rig', VIEWER)).body.estopped, 5000, 'reset');
  jog.velocity_m_per_s = -0.001; // inward again: outward would leave the travel (422)
  assert.equal((await apiCall('POST', '/api/v1/rig/jog', OPERATOR, jog)).status, 200);
  await new Promise((r) => setTimeout(r, 300));
  await page.keyboard.press('Escape');
  await waitFor(async () => (await apiCall('GET', '/api/v1/rig', VIEWER)).body.estopped, 5000, 'e-stop by Escape');
  await assertStill();
  assert.equal((await apiCall('POST', '/api/v1/rig/reset', OPERATOR)).status, 200);
  await page.close();
});

test('a viewer sees everything but cannot start a run', async () => {
  const { page, errors } = await openPage(VIEWER);
  await page.click('[data-view=control]');
  assert.equal(await page.isDisabled('#start'), true);
  assert.match(await page.getAttribute('#start', 'title'), /viewer/);
  assert.equal(await page.isDisabled('#estop'), false, 'anyone may press the e-stop');
  assert.equal(await page.isDisabled('#validate'), false);
  assert.deepEqual(errors, []);
  await page.close();
});

test('completed runs are listed, download as CSV, compare as two series, and analyse', async () => {
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  const ids = [];
  for (let i = 0; i < 2; i++) {
    const r = await apiCall('POST', '/api/v1/runs', OPERATOR, SHORT);
    assert.equal(r.status, 201, JSON.stringify(r.body));
    ids.push(r.body.id);
  }
  for (const id of ids) assert.equal((await waitRunEnd(id)).state, 'done');
  const { page, errors } = await openPage(VIEWER);
  await page.click('[data-view=runs]');
  await page.waitForSelector(`tr[data-id="${ids[1]}"]`, { timeout: 5000 });
  await page.click(`tr[data-id="${ids[0]}"] td:nth-child(3)`);
  await page.waitForFunction(() => !document.querySelector('#rundetail').hidden && window.biax.state.charts.run, null, { timeout: 10000 });
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#dlcsv')]);
  const path = join(SHOTS, 'run.csv');
  await download.saveAs(path);
  const { readFileSync } = await import('node:fs');
  const lines = readFileSync(path, 'utf8').trim().split('\n');
  const header = lines[0].split(',');
  assert.ok(header.includes('void_ratio') && header.includes('stress_x_pa'), header.join(','));
  const rec = (await apiCall('GET', `/api/v1/runs/${ids[0]}`, VIEWER)).body;
  assert.equal(lines.length - 1, rec.sample_count);
  await page.check(`input[data-id="${ids[0]}"]`);
  await page.check(`input[data-id="${ids[1]}"]`);
  await page.check('#align');
  await page.click('#compare');
  await page.waitForFunction(() => window.biax.state.charts.cmp && window.biax.state.charts.cmp.series.length === 3, null, { timeout: 10000 });
  assert.match(await page.textContent('#cmpnote'), /aligned/);
  await page.screenshot({ path: join(SHOTS, 'runs-compare.png'), fullPage: true });
  // The analysis of the same two runs: rescaled derivatives, the fit, the collapse score.
  await page.click('#analyse');
  await page.waitForFunction(() => window.biax.state.charts.ana && window.biax.state.analysis, null, { timeout: 20000 });
  const report = await page.evaluate(() => window.biax.state.analysis);
  assert.deepEqual(report.curves.map((c) => c.run).sort((a, b) => a - b), [...ids].sort((a, b) => a - b));
  for (const c of report.curves) {
    assert.ok(c.samples >= 12, `run ${c.run}: ${c.samples} loading samples`);
    assert.ok(c.derivative.some((p) => p.scaled_compressibility > 0), `run ${c.run}: E falls with σ`);
  }
  // Two curves plus the fitted relation (and uPlot's x series).
  const fitted = report.fit ? 1 : 0;
  assert.equal(await page.evaluate(() => window.biax.state.charts.ana.series.length), 1 + 2 + fitted);
  const summary = await page.textContent('#anasummary');
  assert.match(summary, /collapse score, r-rescaled/);
  if (report.collapse) assert.ok(summary.includes(report.collapse.score.toFixed(3)), summary);
  if (report.fit) assert.ok(summary.includes(Number(report.fit.lambda_m.value).toExponential(3)), summary);
  else assert.ok(summary.includes(report.fit_note), summary);
  await page.screenshot({ path: join(SHOTS, 'runs-analysis.png'), fullPage: true });
  assert.deepEqual(errors, []);
  // A bad option is refused by the API (the browser logs the 400), and the page says why.
  await page.fill('#abandwidth', '9');
  await page.click('#analyse');
  await page.waitForFunction(() => /bandwidth_decades/.test(document.querySelector('.note[data-for="analyse"]').textContent), null, { timeout: 10000 });
  assert.ok(errors.every((e) => e.includes('status of 400')), errors.join('\n'));
  await page.close();
});

// The note a button writes its answer into (see `act` in app.js).
const note = (page, id) => page.locator(`.note[data-for="${id}"]`);

async function loadProtocol(page, protocol) {
  await page.click('[data-view=control]');
  if (!(await page.isVisible('#protojson'))) await page.click('#view-control details summary');
  await page.fill('#protojson', JSON.stringify(protocol));
  await page.dispatchEvent('#protojson', 'change');
}

test('refusals show beside the button that was clicked, in operator words, with the button that fixes it', async () => {
  await apiCall('DELETE', '/api/v1/rig/control', OPERATOR);
  const { page } = await openPage(OPERATOR);
  // The header's Reset without control: the answer pops under the button itself.
  await page.click('#reset');
  await note(page, 'reset').getByText("You don't have control of the rig.").waitFor({ timeout: 5000 });
  await page.screenshot({ path: join(SHOTS, 'refusal-reset.png') });
  await note(page, 'reset').getByRole('button', { name: 'Take control' }).click();
  await note(page, 'reset').getByText(/Control taken\. Reset/).waitFor({ timeout: 5000 });
  assert.equal((await apiCall('GET', '/api/v1/rig', VIEWER)).body.control.holder, 'olga');

  // Start without control: no API text; "Take control" takes it and starts the run.
  await apiCall('DELETE', '/api/v1/rig/control', OPERATOR);
  await loadProtocol(page, SHORT);
  await page.click('#start');
  await note(page, 'start').getByText("You don't have control of the rig.").waitFor({ timeout: 5000 });
  assert.doesNotMatch(await note(page, 'start').textContent(), /api\/v1|POST/);
  const nb = await note(page, 'start').boundingBox();
  const bb = await page.locator('#start').boundingBox();
  assert.ok(nb.y >= bb.y + bb.height - 1 && nb.y - (bb.y + bb.height) < 80, `the note is not beside the button: ${JSON.stringify({ nb, bb })}`);
  await page.screenshot({ path: join(SHOTS, 'refusal-start.png'), fullPage: true });
  await note(page, 'start').getByRole('button', { name: 'Take control' }).click();
  await note(page, 'start').getByText(/Control taken\. run \d+ created/).waitFor({ timeout: 5000 });
  const id = Number((await note(page, 'start').textContent()).match(/run (\d+) created/)[1]);
  await apiCall('POST', `/api/v1/runs/${id}/abort`, OPERATOR);
  await waitRunEnd(id);

  // Someone else holds control: who, and for how long.
  await apiCall('DELETE', '/api/v1/rig/control', OPERATOR);
  assert.equal((await apiCall('POST', '/api/v1/rig/control', OTHER)).status, 200);
  await page.click('#tare');
  await note(page, 'tare').getByText(/otto has control of the rig for another \d+ min/).waitFor({ timeout: 5000 });
  await apiCall('DELETE', '/api/v1/rig/control', OTHER);

  // A stopped rig: why, and a Reset button (which does not restart anything by itself).
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  await apiCall('POST', '/api/v1/rig/estop', OPERATOR);
  await waitFor(async () => (await apiCall('GET', '/api/v1/rig', VIEWER)).body.estopped, 5000, 'e-stop');
  await page.click('#start');
  await note(page, 'start').getByText(/The rig is stopped \(emergency stop\)\./).waitFor({ timeout: 5000 });
  await page.screenshot({ path: join(SHOTS, 'refusal-stopped.png'), fullPage: true });
  await note(page, 'start').getByRole('button', { name: 'Reset' }).click();
  await note(page, 'start').getByText(/armed again/).waitFor({ timeout: 5000 });
  assert.equal((await apiCall('GET', '/api/v1/rig', VIEWER)).body.estopped, false);

  // A protocol the rig cannot run: every problem, listed.
  const bad = structuredClone(SHORT);
  bad.steps[1].compact.drive.speed_m_per_s = 5;
  bad.steps[2].move.positions_m.x_plus = 0.5;
  await loadProtocol(page, bad);
  await page.click('#validate');
  await note(page, 'validate').locator('li').first().waitFor({ timeout: 10000 });
  assert.match(await note(page, 'validate').textContent(), /The protocol has \d+ problems?:/);
  assert.ok(await note(page, 'validate').locator('li').count() >= 2);
  await page.screenshot({ path: join(SHOTS, 'refusal-protocol.png'), fullPage: true });
  await page.close();
});

// Every axis of every chart: two labels at least, no label equal to its neighbour, and each
// label the value of its tick (2.25 must not read "2.3").
function assertDistinctTicks({ ticks, splits }, charts) {
  for (const name of charts) {
    const axes = ticks[name];
    assert.ok(axes && axes.length === 2, `${name}: no axis labels recorded`);
    axes.forEach((labels, i) => {
      splits[name][i].forEach((v, k) => {
        if (v == null || labels[k] === '') return;
        const step = Math.min(...splits[name][i].slice(1).map((w, j) => Math.abs(w - splits[name][i][j])));
        assert.ok(Math.abs(Number(labels[k]) - v) <= Math.max(step * 1e-3, Math.abs(v) * 1e-9), `${name} axis ${i}: "${labels[k]}" labels a tick at ${v}`);
      });
      const shown = labels.filter((l) => l !== '');
      assert.ok(shown.length >= 2, `${name} axis ${i}: ${JSON.stringify(labels)}`);
      for (let k = 1; k < shown.length; k++) assert.notEqual(shown[k], shown[k - 1], `${name} axis ${i} repeats a label: ${JSON.stringify(labels)}`);
    });
  }
}

const ticksOf = (page) => page.evaluate(() => ({ ticks: window.__biaxTicks, splits: window.__biaxSplits }));

test('every chart axis has two or more labels, each its tick value, no two neighbours the same, at any range', async () => {
  const runs = (await apiCall('GET', '/api/v1/runs?state=done', VIEWER)).body.items;
  assert.ok(runs.length >= 1, 'a finished run to look at');
  const { page, errors } = await openPage(VIEWER);
  await page.waitForFunction(() => window.biax.state.live.t.length > 20, null, { timeout: 10000 });
  await page.click('[data-view=runs]');
  await page.click(`tr[data-id="${runs[0].id}"] td:nth-child(3)`);
  await page.waitForFunction(() => window.biax.state.charts.run && window.__biaxTicks.run, null, { timeout: 10000 });
  // The live E–σx chart has points only while a run compacts; uPlot draws no axes without data.
  const withData = await page.evaluate(() => Object.entries(window.biax.state.charts).filter(([, c]) => c.data[0].length > 0).map(([k]) => k));
  assert.ok(['stress', 'pos', 'run'].every((k) => withData.includes(k)), withData.join());
  assertDistinctTicks(await ticksOf(page), withData);
  // Narrow ranges: a void ratio that moves in the fourth decimal (uPlot's own labels read
  // "1.844" five times), stresses within ±10 % of 1000 kPa (one "1,000" on a log axis).
  for (const [xs, ys] of [
    [[900, 950, 1000, 1050, 1100], [1.8440, 1.8441, 1.8442, 1.8443, 1.8444]],
    [[0.011, 0.02, 0.05, 0.2, 80], [2.1, 2.1, 2.09, 2.0, 1.7]],
    [[40.01, 40.02, 40.03], [0.51234, 0.51235, 0.51236]],
    [[0.5, 5, 80], [2.33, 1.9, 1.5]],
  ]) {
    await page.evaluate(([x, y]) => {
      const c = window.biax.state.charts.run;
      delete window.__biaxTicks.run;
      c.setData([x, y, ...[1, 2, 3, 4].map(() => x.map(() => null))]);
    }, [xs, ys]);
    await page.waitForFunction(() => window.__biaxTicks.run && window.__biaxTicks.run.length === 2, null, { timeout: 5000 });
    assertDistinctTicks(await ticksOf(page), ['run']);
  }
  await page.screenshot({ path: join(SHOTS, 'ticks-narrow.png'), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});

test('the runs list tells runs apart (backend, rig, duration) and the events say how far into the run', async () => {
  const runs = (await apiCall('GET', '/api/v1/runs?state=done', VIEWER)).body.items;
  const { page, errors } = await openPage(VIEWER);
  await page.click('[data-view=runs]');
  const row = page.locator(`tr[data-id="${runs[0].id}"]`);
  await row.waitFor({ timeout: 5000 });
  const headers = await page.$$eval('#runtable thead th', (ths) => ths.map((th) => th.textContent));
  const cell = async (name) => row.locator(`td:nth-child(${headers.indexOf(name) + 1})`).textContent();
  assert.equal(await cell('backend'), 'kinematic');
  assert.equal(await cell('rig'), runs[0].rig || '—');
  assert.match(await cell('duration'), /^\d+(\.\d)? s$|^\d+ min \d\d s$/);
  await row.locator('td:nth-child(3)').click();
  await page.waitForSelector('#rdevents li', { timeout: 10000 });
  const items = await page.$$eval('#rdevents li', (lis) => lis.map((li) => [li.querySelector('.trun').textContent, li.textContent]));
  assert.ok(items.every(([t]) => /^\+\d/.test(t)), JSON.stringify(items));
  const step = items.find(([, text]) => /step 1 .*started/.test(text));
  assert.ok(step && step[0] !== '+0.0 s', `the compaction starts some time into the run: ${JSON.stringify(items)}`);
  // E–σx by phase: by default the compaction (no approach, the axis from the first loading
  // stress); "show all" brings the approach and the low-stress tail back.
  await page.waitForFunction(() => window.biax.state.charts.run && window.biax.state.runPoints, null, { timeout: 10000 });
  const view = () => page.evaluate(() => {
    const c = window.biax.state.charts.run;
    const label = (i) => c.series[i].label;
    const count = (i) => c.data[i].filter((v) => v != null).length;
    return { n: c.data[0].length, min: c.data[0][0], approach: count(c.series.findIndex((x) => x.label === 'approach')), loading: count(1), labels: [1, 2, 3].map(label) };
  });
  const compaction = await view();
  assert.deepEqual(compaction.labels, ['loading', 'unloading', 'hold']);
  assert.ok(compaction.loading > 10 && compaction.approach === 0, JSON.stringify(compaction));
  const firstLoad = await page.evaluate(() => Math.min(...window.biax.state.runPoints.filter((p) => p.cls === 'loading').map((p) => p.x)));
  assert.ok(compaction.min >= firstLoad, `the axis starts below the compaction: ${compaction.min} < ${firstLoad}`);
  await page.check('#rundetail .showall');
  const everything = await view();
  assert.ok(everything.n > compaction.n && everything.approach > 0, JSON.stringify(everything));
  await page.uncheck('#rundetail .showall');
  // The specimen is listed in full: every key, none cut off.
  const spec = await page.textContent('#rdspec');
  for (const k of ['mass_kg', 'preparation.sieving.mesh_m', 'preparation.grease', 'calibrations']) assert.ok(spec.includes(k), spec);
  await page.screenshot({ path: join(SHOTS, 'run-detail.png'), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});

test('the live view says what is in the box, warns when it was compacted, and shows a stalled control loop', async () => {
  const page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
  // The daemon's answers with the fields a rig that reports them adds.
  await page.route('**/api/v1/rig', async (route) => {
    const response = await route.fetch();
    const json = await response.json();
    json.specimen = { name: 'cip-7', powder: 'carbonyl iron powder', filled_by_run: 3, runs_since_filled: 2, summary: 'cip-7: carbonyl iron powder, 1.35 kg, sieved' };
    json.loop_health = { watchdog_s: 0.05, stalls: 2, last_stall_s: 0.42, last_stall_ago_s: 12, message: 'the control loop stalled for 0.42 s (watchdog 0.05 s): samples in it are late and the supervisor was blind' };
    await route.fulfill({ response, json });
  });
  await page.goto(`${base}/?token=${OPERATOR}`);
  const live = page.locator('#view-live .specimen-state');
  await live.getByText(/Specimen in the box: cip-7: carbonyl iron powder.*Already compacted by 2 runs — New specimen\?/).waitFor({ timeout: 10000 });
  assert.match(await live.getAttribute('class'), /warn/);
  assert.equal(await live.locator('#newspec-live').isVisible(), true);
  await page.locator('#loopwarn').getByText(/stalled for 0\.42 s/).waitFor({ timeout: 5000 });
  await page.screenshot({ path: join(SHOTS, 'live-specimen.png') });
  await page.close();
});

test('New specimen queues the filling run first, with the protocol in the editor', async (t) => {
  if ((await apiCall('POST', '/api/v1/rig/specimen', VIEWER)).status === 404) {
    t.skip('this daemon has no POST /api/v1/rig/specimen yet');
    return;
  }
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  const { page } = await openPage(OPERATOR);
  const named = structuredClone(SHORT);
  await loadProtocol(page, named);
  await page.click('#newspec');
  await note(page, 'newspec').getByText(/"New specimen" run \d+ queued first/).waitFor({ timeout: 10000 });
  const id = Number((await note(page, 'newspec').textContent()).match(/run (\d+) queued/)[1]);
  const rec = (await apiCall('GET', `/api/v1/runs/${id}`, VIEWER)).body;
  assert.match(rec.start.name, /^New specimen/);
  assert.equal((await waitRunEnd(id)).state, 'done');
  await page.click('[data-view=live]');
  const live = page.locator('#view-live .specimen-state');
  await live.getByText(new RegExp(`Specimen in the box: .*filled by run ${id}`)).first().waitFor({ timeout: 5000 });
  assert.doesNotMatch(await live.getAttribute('class'), /warn/);
  await page.locator('#liveevents').getByText(/specimen/).first().waitFor({ timeout: 5000 });
  await page.screenshot({ path: join(SHOTS, 'new-specimen.png'), fullPage: true });
  await page.close();
});

test('a protocol that needs a fresh specimen is refused beside Start, and "New specimen, then start" queues both', async (t) => {
  if ((await apiCall('POST', '/api/v1/rig/specimen', VIEWER)).status === 404) {
    t.skip('this daemon has no POST /api/v1/rig/specimen yet');
    return;
  }
  await apiCall('POST', '/api/v1/rig/control', OPERATOR);
  // Compact whatever is in the box once, so it is used.
  const used = await apiCall('POST', '/api/v1/runs', OPERATOR, SHORT);
  assert.equal(used.status, 201, JSON.stringify(used.body));
  await waitRunEnd(used.body.id);
  const { page } = await openPage(OPERATOR);
  await loadProtocol(page, { ...structuredClone(SHORT), start: { fresh_specimen: true } });
  await page.click('#start');
  await note(page, 'start').getByText('The rig is not where this protocol starts:').waitFor({ timeout: 5000 });
  assert.match(await note(page, 'start').locator('li').first().textContent(), /already compacted by \d+ run/);
  await page.screenshot({ path: join(SHOTS, 'refusal-not-at-start.png'), fullPage: true });
  await note(page, 'start').getByRole('button', { name: 'New specimen, then start' }).click();
  await note(page, 'start').getByText(/New specimen queued first; run \d+ created/).waitFor({ timeout: 10000 })
    .catch(async (e) => { throw new Error(`${await note(page, 'start').textContent()} (${e.message})`); });
  const id = Number((await note(page, 'start').textContent()).match(/run (\d+) created/)[1]);
  assert.equal((await waitRunEnd(id)).state, 'done');
  await page.close();
});

test('the charts zoom with the wheel and pan with shift-drag', async () => {
  const { page, errors } = await openPage(VIEWER);
  await page.waitForFunction(() => window.biax.state.live.t.length > 20, null, { timeout: 10000 });
  await page.click('#freeze');
  const box = await page.locator('#c-stress .u-over').boundingBox();
  const span = () => page.evaluate(() => { const s = window.biax.state.charts.stress.scales.x; return [s.min, s.max]; });
  const [a0, b0] = await span();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.wheel(0, -300);
  const [a1, b1] = await span();
  assert.ok(b1 - a1 < b0 - a0, `wheel did not zoom: ${b0 - a0} → ${b1 - a1}`);
  await page.keyboard.down('Shift');
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 100, box.y + box.height / 2);
  await page.mouse.up();
  await page.keyboard.up('Shift');
  const [a2, b2] = await span();
  assert.ok(a2 < a1 && Math.abs((b2 - a2) - (b1 - a1)) < 1e-6 * (b1 - a1 + 1), `shift-drag did not pan: ${a1}..${b1} → ${a2}..${b2}`);
  // Live data keeps flowing without undoing the operator's view.
  await page.click('#freeze');
  await page.waitForTimeout(500);
  const [a3, b3] = await span();
  assert.ok(Math.abs(a3 - a2) < 1e-9 && Math.abs(b3 - b2) < 1e-9, 'live updates reset the zoom');
  assert.deepEqual(errors, []);
  await page.close();
});

test('on the real backend: devices powered after the daemon, each Modbus link shown, and which one went down', async () => {
  // A free port for the simulated devices, which come up only after the daemon.
  const { createServer } = await import('node:net');
  const port = await new Promise((res) => { const srv = createServer(); srv.listen(0, '127.0.0.1', () => { const p = srv.address().port; srv.close(() => res(p)); }); });
  const address = `127.0.0.1:${port}`;
  const { readFileSync } = await import('node:fs');
  const example = readFileSync(join(ROOT, 'hardware', 'examples', 'real-sim-devices.toml'), 'utf8');
  assert.ok(example.includes('tcp = "127.0.0.1:5020"'));
  const rigFile = join(mkdtempSync(join(tmpdir(), 'biax-dash-rig-')), 'rig.toml');
  writeFileSync(rigFile, example.replace('tcp = "127.0.0.1:5020"', `tcp = "${address}"`));
  let real, sim;
  try {
    real = await startDaemon(['--rig-file', rigFile]);
    // Without its devices the page says why the rig is not ready, and keeps trying.
    const page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    await page.goto(`${real.url}/?token=${VIEWER}`);
    await page.waitForFunction((a) => document.querySelector('#loginerr').textContent.includes(a), address, { timeout: 15000 });
    assert.match(await page.textContent('#loginerr'), /The rig is not ready: .*refused.*Trying again/);
    await page.screenshot({ path: join(SHOTS, 'links-not-ready.png'), fullPage: true });
    // The devices come up: the page gets in by itself.
    sim = spawn(BIN, ['sim-devices', '--tcp', address], { stdio: ['ignore', 'ignore', 'pipe'] });
    await page.waitForSelector('#links tr[data-link="sim"]', { timeout: 20000 });
    const cells = async () => page.$$eval('#links tr[data-link="sim"] td', (tds) => tds.map((td) => td.textContent));
    await page.waitForFunction(() => {
      const td = document.querySelectorAll('#links tr[data-link="sim"] td');
      return td.length && td[2].textContent === 'up' && Number(td[4].textContent) > 0;
    }, null, { timeout: 10000 });
    let row = await cells();
    assert.equal(row[1], `modbus tcp://${address}`);
    assert.match(row[11], /1: x_minus drive.*13: lc3 amplifier/);
    // What failed before the devices came up stays on view until something else fails.
    assert.match(row[3], /refused/);
    // The first samples failed, so the supervisor tripped and waits for a reset.
    assert.match(await page.textContent('#supervisor'), /TRIPPED/);
    await page.screenshot({ path: join(SHOTS, 'links-up.png'), fullPage: true });
    // The devices go away: the link shows down, with the failure that took it down.
    sim.kill('SIGKILL');
    await page.waitForFunction(() => {
      const td = document.querySelectorAll('#links tr[data-link="sim"] td');
      return td.length && td[2].textContent === 'down';
    }, null, { timeout: 10000 });
    row = await cells();
    assert.match(row[3], new RegExp(`disconnected: modbus tcp://${address.replace(/\./g, '\\.')}, unit \\d+`));
    assert.ok(!row[8].includes('NaN'), row[8]);
    await page.screenshot({ path: join(SHOTS, 'links-down.png'), fullPage: true });
    assert.deepEqual(errors, []);
    await page.close();
  } finally {
    if (sim) sim.kill('SIGKILL');
    if (real) real.proc.kill('SIGTERM');
  }
});

test('on the real backend a new specimen waits for the operator to empty and to fill the box, says so beside Resume, and goes on when resumed', async () => {
  const { createServer } = await import('node:net');
  const port = await new Promise((res) => { const srv = createServer(); srv.listen(0, '127.0.0.1', () => { const p = srv.address().port; srv.close(() => res(p)); }); });
  const address = `127.0.0.1:${port}`;
  const { readFileSync } = await import('node:fs');
  const example = readFileSync(join(ROOT, 'hardware', 'examples', 'real-sim-devices.toml'), 'utf8');
  const rigFile = join(mkdtempSync(join(tmpdir(), 'biax-dash-rig-')), 'rig.toml');
  writeFileSync(rigFile, example.replace('tcp = "127.0.0.1:5020"', `tcp = "${address}"`));
  // The devices first this time, so the daemon's first samples are good.
  const sim = spawn(BIN, ['sim-devices', '--tcp', address], { stdio: ['ignore', 'ignore', 'pipe'] });
  let real;
  try {
    await new Promise((r) => setTimeout(r, 1000));
    real = await startDaemon(['--rig-file', rigFile]);
    const call = async (method, path, token, body) => {
      const r = await fetch(real.url + path, { method, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body: body === undefined ? undefined : JSON.stringify(body) });
      return { status: r.status, body: await r.json().catch(() => null) };
    };
    await waitFor(async () => (await call('GET', '/api/v1/rig', VIEWER)).status === 200, 20000, 'the real rig to be ready');
    await call('POST', '/api/v1/rig/control', OPERATOR);
    const sup = (await call('GET', '/api/v1/rig', VIEWER)).body.supervisor;
    if (sup.state !== 'armed') assert.equal((await call('POST', '/api/v1/rig/reset', OPERATOR)).status, 200);
    const { page, errors } = await openPage(OPERATOR, real.url);
    await loadProtocol(page, SHORT);
    await page.click('#newspec');
    await note(page, 'newspec').getByText(/"New specimen" run \d+ queued first/).waitFor({ timeout: 10000 })
      .catch(async (e) => { throw new Error(`${await note(page, 'newspec').textContent()} (${e.message})`); });
    const id = Number((await note(page, 'newspec').textContent()).match(/run (\d+) queued/)[1]);
    await page.click('[data-view=live]');
    const banner = page.locator('#pausedbar');
    // First the old specimen out (the tare needs an empty box), then the new one in.
    await banner.getByText(new RegExp(`Run ${id} is paused: waiting for the operator: empty the box`)).waitFor({ timeout: 60000 });
    await page.click('#resume-live');
    await banner.getByText(new RegExp(`Run ${id} is paused: waiting for the operator: fill the box with carbonyl iron powder`)).waitFor({ timeout: 60000 });
    await page.screenshot({ path: join(SHOTS, 'real-fill-the-box.png') });
    await page.click('#resume-live');
    const run = await waitFor(async () => {
      const r = await call('GET', `/api/v1/runs/${id}`, VIEWER);
      return ['done', 'aborted', 'faulted'].includes(r.body.state) ? r.body : null;
    }, 60000, 'the new-specimen run to end');
    assert.equal(run.state, 'done', JSON.stringify(run.stop));
    await banner.waitFor({ state: 'hidden', timeout: 5000 });
    await page.locator('#view-live .specimen-state').getByText(/filled by hand/).waitFor({ timeout: 5000 });
    assert.deepEqual(errors.filter((e) => !/status of (409|404)/.test(e)), []);
    await page.close();
  } finally {
    sim.kill('SIGKILL');
    if (real) real.proc.kill('SIGTERM');
  }
});

// The shipped example, quicker (the same shortening as scripts/operator_day.py --quick).
function quick(protocol) {
  const p = structuredClone(protocol);
  for (const s of p.steps) {
    if (s.approach) s.approach.speed_m_per_s = 0.002;
    if (s.compact) { s.compact.drive = { mode: 'velocity', speed_m_per_s: 0.002 }; s.until = { stress_pa: 20000 }; }
    if (s.hold) s.hold.duration_s = 1;
    if (s.unload) s.unload.rate_pa_per_s = 20000;
  }
  return p;
}

test("an operator's day from the dashboard: the paper's two protocols back to back, a new specimen before each", async () => {
  const { page, errors } = await openPage(OPERATOR);
  await page.click('[data-view=control]');
  await page.click('#take');
  await note(page, 'take').getByText(/control: olga/).waitFor({ timeout: 10000 });
  const examples = (await apiCall('GET', '/api/v1/protocols', VIEWER)).body.items;
  const ids = [];
  for (const name of ['uniaxial_x', 'uniaxial_x_precompacted_z']) {
    const shipped = examples.find((it) => it.name === name && it.source === 'example');
    assert.ok(shipped, `${name} is listed`);
    assert.equal(shipped.protocol.start.box_at_filling_size, true, 'it asks for the filling size');
    await loadProtocol(page, quick(shipped.protocol));
    await page.click('#newspec');
    await note(page, 'newspec').getByText(/"New specimen" run \d+ queued first/).waitFor({ timeout: 10000 });
    const fill = Number((await note(page, 'newspec').textContent()).match(/run (\d+) queued/)[1]);
    assert.equal((await waitRunEnd(fill)).state, 'done', `new specimen for ${name}`);
    await page.click('#start');
    await note(page, 'start').getByText(/run \d+ created/).waitFor({ timeout: 10000 });
    const id = Number((await note(page, 'start').textContent()).match(/run (\d+) created/)[1]);
    const run = await waitFor(async () => {
      const r = await apiCall('GET', `/api/v1/runs/${id}`, VIEWER);
      return ['done', 'aborted', 'faulted'].includes(r.body.state) ? r.body : null;
    }, 180000, `run ${id} (${name}) to end`);
    assert.equal(run.state, 'done', `${name}: ${run.stop_reason}`);
    ids.push(id);
  }
  // Both in the runs list, told apart by name, with backend and duration.
  await page.click('[data-view=runs]');
  await page.click('#refresh');
  for (const id of ids) {
    const idCell = page.locator('td:nth-child(2)', { hasText: new RegExp(`^\\s*${id}\\s*$`) });
    const row = page.locator('#runtable tbody tr').filter({ has: idCell }).first();
    await row.waitFor({ timeout: 10000 });
    assert.match(await row.textContent(), /done.*kinematic/s);
  }
  await page.screenshot({ path: join(SHOTS, 'operator-day.png'), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});
