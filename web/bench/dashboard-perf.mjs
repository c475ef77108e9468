// Dashboard performance benchmark (prints figures, asserts nothing):
//   node web/bench/dashboard-perf.mjs [seconds]      (default 120; the goal is stated for 3600)
// Starts the daemon with a 1 kHz control loop, opens the live view with the display at 30 Hz,
// runs a long compaction so the charts move, and every 10 s prints the JS heap size and the
// frame timings (requestAnimationFrame intervals: mean fps, p99 frame time) of the last window.
// Goal: ≥ 30 fps held and a bounded heap over a 1-hour run.
import { spawn } from 'node:child_process';
import { mkdtempSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const seconds = Number(process.argv[2] || 120);
const ROOT = resolve(import.meta.dirname, '..', '..');
const BIN = process.env.BIAX_BIN || join(ROOT, 'target', 'debug', 'biax');
const TOKEN = 'perf-operator-token-00000001';

const dir = mkdtempSync(join(tmpdir(), 'biax-perf-'));
const cfg = join(dir, 'biax.toml');
writeFileSync(cfg, `listen = "127.0.0.1:0"\ndata_dir = "${join(dir, 'data')}"\ncontrol_rate_hz = 1000.0\n[[tokens]]\nname = "perf"\ntoken = "${TOKEN}"\nrole = "operator"\n`);
const daemon = spawn(BIN, ['serve', '--config', cfg], { stdio: ['ignore', 'ignore', 'pipe'], env: { ...process.env, RUST_LOG: 'warn' } });
const base = await new Promise((res, rej) => {
  let buf = '';
  daemon.stderr.on('data', (d) => { buf += d; const m = buf.match(/on http:\/\/([0-9.:]+)\//); if (m) res(`http://${m[1]}`); });
  setTimeout(() => rej(new Error(`daemon did not start: ${buf}`)), 30000);
});
const call = (method, path, body) => fetch(base + path, { method, headers: { Authorization: `Bearer ${TOKEN}`, 'Content-Type': 'application/json' }, body: body && JSON.stringify(body) });

// A slow compaction that lasts the whole benchmark.
await call('POST', '/api/v1/rig/control', { ttl_s: 86400 });
const protocol = {
  metadata: { name: 'dashboard perf' },
  specimen: { powder: 'cip', mass_kg: 1.35, particle_density_kg_per_m3: 7800, median_diameter_m: 1.94e-6,
    preparation: { sieving: { mesh_m: 0.0005, method: 'hand' }, precompaction_z: { kind: 'none' }, grease: true, membranes: true } },
  steps: [{ compact: { axis: 'x', drive: { mode: 'velocity', speed_m_per_s: Math.min(0.004, 0.03 / seconds) } }, until: { time_s: seconds } }],
};
await call('POST', '/api/v1/runs', protocol);

const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update', '--no-first-run', '--enable-precise-memory-info'] });
const page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
await page.goto(`${base}/?token=${TOKEN}`);
await page.waitForFunction(() => window.biax && window.biax.state.last, null, { timeout: 15000 });
await page.selectOption('#rate', '30');
await page.evaluate(() => {
  window.__frames = [];
  let last = performance.now();
  const loop = (t) => { window.__frames.push(t - last); last = t; requestAnimationFrame(loop); };
  requestAnimationFrame(loop);
});
console.log(`dashboard perf: daemon at 1 kHz, display 30 Hz, ${seconds} s`);
const t0 = Date.now();
while (Date.now() - t0 < seconds * 1000) {
  await new Promise((r) => setTimeout(r, 10000));
  const m = await page.evaluate(() => {
    const f = window.__frames.splice(0);
    const sorted = [...f].sort((a, b) => a - b);
    const mean = f.reduce((a, b) => a + b, 0) / Math.max(f.length, 1);
    return { fps: 1000 / mean, p99: sorted[Math.floor(sorted.length * 0.99)] || 0, heap: performance.memory ? performance.memory.usedJSHeapSize : 0, points: window.biax.state.live.t.length };
  });
  console.log(`t=${((Date.now() - t0) / 1000).toFixed(0).padStart(5)} s  fps ${m.fps.toFixed(1)}  frame p99 ${m.p99.toFixed(1)} ms  JS heap ${(m.heap / 1e6).toFixed(1)} MB  points per series ${m.points}`);
}
await browser.close();
daemon.kill('SIGTERM');
