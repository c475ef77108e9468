// The biax dashboard: live view, run control, runs. Plain ES module; charts by uPlot
// (served by the daemon from the npm package; nothing is fetched from the internet).

/* global uPlot */
const $ = (s, el = document) => el.querySelector(s);
const $$ = (s, el = document) => [...el.querySelectorAll(s)];

// Okabe–Ito: distinguishable with the common colour-vision deficiencies.
const COLOURS = ['#0072B2', '#D55E00', '#009E73', '#CC79A7', '#E69F00', '#56B4E9', '#000000', '#F0E442'];
const PLATES = ['x_minus', 'x_plus', 'y_minus', 'y_plus'];
const MAX_POINTS = 3000;

const S = {
  token: localStorage.getItem('biax.token') || '',
  role: null,
  me: null,
  rig: null,
  es: null,
  rate: 10,
  frozen: false,
  live: { t: [], sx: [], sy: [], sz: [], p: [[], [], [], []], e: [], sxe: [], cls: [] },
  // The run the live samples belong to: its protocol and current step (for the phase colours).
  liveRun: { id: null, protocol: null, step: null, label: null, path: null, lastSx: null },
  showAll: false,
  runPoints: null,
  charts: {},
  last: null,
  lastRun: null,
  schema: null,
  protocol: null,
  selectedRun: null,
};

// ---------- HTTP ----------
class ApiError extends Error {
  constructor(status, body) {
    const e = body && body.error;
    super(e ? e.message : `HTTP ${status}`);
    this.status = status;
    this.code = e && e.code;
    this.field = e && e.field;
    this.details = e && e.details;
  }
}

async function api(method, path, body, raw = false) {
  const headers = { Authorization: `Bearer ${S.token}` };
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : (typeof body === 'string' ? body : JSON.stringify(body)) });
  if (raw) {
    if (!r.ok) throw new ApiError(r.status, await r.json().catch(() => null));
    return r;
  }
  const data = await r.json().catch(() => null);
  if (!r.ok) throw new ApiError(r.status, data);
  return data;
}

function say(el, text, bad = false) {
  el.textContent = text;
  el.classList.toggle('err', bad);
}

// ---------- Buttons: busy, answers and refusals where the operator clicked ----------
// Every button that asks the daemon for something goes through `act`: the button is disabled
// while the request runs (a dry run takes seconds), and what came back is written in a note
// right beside it — a refusal in the operator's words, with the button that fixes it.

// A refusal found here, before asking the daemon (no active run, a JSON that does not parse).
class Refusal extends Error {}

// The note that belongs to a button: one per row of buttons, right after the row (the latest
// answer of the row replaces the one before, so notes never stack out of order); in the
// header, a small pop-under, since the header has no room for a line of text.
function noteFor(btn) {
  const row = btn.closest('.status, .buttons, .toolbar, .paused-state');
  const pop = !!row && row.classList.contains('status');
  let note = row ? document.querySelector(`.note[data-row="${rowKey(row)}"]`) : null;
  if (!note) {
    note = document.createElement('div');
    note.className = 'note';
    note.dataset.row = rowKey(row || btn);
    note.setAttribute('role', 'status');
    note.setAttribute('aria-live', 'polite');
    note.hidden = true;
    if (pop) {
      note.classList.add('pop');
      row.append(note);
    } else {
      (row || btn).after(note);
    }
  }
  note.dataset.for = btn.id || btn.dataset.note;
  return note;
}

// A stable name for a row of buttons (its first button's id).
function rowKey(row) {
  if (!row.dataset.row) row.dataset.row = (row.querySelector('button[id]') || row).id || `row${Math.random().toString(36).slice(2, 8)}`;
  return row.dataset.row;
}

// Write into a note: a line of text, an optional list, optional fix buttons.
function showNote(note, { text, kind = 'ok', list = [], fixes = [] }) {
  note.hidden = false;
  note.className = `note ${kind}${note.classList.contains('pop') ? ' pop' : ''}`;
  // A pop-under that only says "done" goes away by itself; a refusal stays until dismissed.
  clearTimeout(note.fade);
  if (kind === 'ok' && note.classList.contains('pop')) note.fade = setTimeout(() => { note.hidden = true; }, 8000);
  const p = document.createElement('span');
  p.className = 'what';
  p.textContent = text;
  const parts = [p];
  if (list.length) {
    const ul = document.createElement('ul');
    for (const item of list) {
      const li = document.createElement('li');
      li.textContent = item;
      ul.append(li);
    }
    parts.push(ul);
  }
  for (const f of fixes) {
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'fix';
    b.dataset.note = `${note.dataset.for}-fix`;
    b.textContent = f.label;
    b.addEventListener('click', () => f.run(b, note));
    parts.push(b);
  }
  if (kind !== 'busy') {
    const x = document.createElement('button');
    x.type = 'button';
    x.className = 'dismiss';
    x.title = 'Dismiss';
    x.setAttribute('aria-label', 'dismiss');
    x.textContent = '×';
    x.addEventListener('click', () => { note.hidden = true; });
    parts.push(x);
  }
  note.replaceChildren(...parts);
}

// Control is leased: a refused "take control" names who has it.
async function takeControl() {
  return api('POST', '/api/v1/rig/control', { ttl_s: 3600 });
}

// Why the rig is stopped: the refusal's own words first (they are of the moment), then the
// latest rig summary.
function stopReason(e) {
  const m = /stopped the rig \((.+)\):/.exec(e.message);
  if (m) return `safety supervisor tripped: ${m[1]}`;
  if (/emergency/i.test(e.message) || (S.rig && S.rig.estopped)) return 'emergency stop';
  const sup = S.rig && S.rig.supervisor;
  return sup && sup.reason ? `safety supervisor tripped: ${sup.reason}` : e.message;
}

// A problem of a protocol (validation details) as one line.
function problemLine(d) {
  if (typeof d === 'string') return d;
  const where = d.path || d.field || '';
  const what = d.message || d.problem || JSON.stringify(d);
  // The daemon's messages continue the path ("= 5 m/s exceeds …") or stand alone.
  return !where ? what : /^[=<>≤≥]/.test(what) ? `${where} ${what}` : `${where}: ${what}`;
}

// Is the rig stopped (e-stop or supervisor trip), as of the latest rig summary?
function rigStopped() {
  return !!S.rig && (S.rig.estopped || ['tripped', 'emergency_stopped', 'estopped'].includes(S.rig.supervisor.state));
}

// A refusal in the operator's words. `retry` repeats the refused request after a fix, and
// `done` describes its answer.
function describeRefusal(e, retry, done) {
  // Commands other than "start a run" refuse a stopped rig with a generic code: the rig's
  // state says why.
  const stopped = e.code === 'rig_stopped' || (['rig_refused', 'conflict'].includes(e.code)
    && (/stopped the rig|emergency/i.test(e.message) || rigStopped()));
  if (e.code === 'control_not_held') {
    return {
      text: "You don't have control of the rig.",
      fixes: [{ label: 'Take control', run: (b, note) => act(b, async () => { await takeControl(); return retry(); }, { note, busy: 'taking control…', done: (r) => `Control taken. ${done(r)}` }) }],
    };
  }
  if (e.code === 'control_held') {
    // The refusal names the holder as of now; the rig summary may be a second old.
    const c = S.rig && S.rig.control;
    const m = /held by ([^\s;,]+)(?: for another (\d+) s)?/.exec(e.message);
    const who = m ? m[1] : c ? c.holder : 'someone else';
    const left = m && m[2] != null ? m[2] : c && c.holder === who ? c.expires_in_s : null;
    return { text: `${who} has control of the rig${left != null ? ` for another ${fmtDuration(Number(left))}` : ''}. Ask them to release it, or wait.` };
  }
  if (stopped) {
    return {
      text: `The rig is stopped (${stopReason(e)}).`,
      // Reset, but do not repeat the command by itself: the operator looks at the rig first.
      fixes: [{ label: 'Reset', run: (b, note) => act(b, () => api('POST', '/api/v1/rig/reset'), { note, busy: 'resetting…', done: () => 'Reset: the rig is armed again. Press the button again to go on.' }) }],
    };
  }
  if (e.code === 'rig_not_ready' || e.status === 503 && /not ready|no sample|devices/.test(e.message)) {
    return { text: `The rig's devices don't answer yet (${e.message}). Wait until they are powered and connected, then try again.` };
  }
  if (e.code === 'rig_not_at_start') {
    // A used specimen, a closed box, stresses left over: a new specimen is the fix, and the
    // run then waits behind it in the queue.
    const list = Array.isArray(e.details) ? e.details.map(problemLine) : [e.message];
    return {
      text: 'The rig is not where this protocol starts:',
      list,
      fixes: [{ label: 'New specimen, then start', run: (b, note) => act(b, async () => { await untilQueued((await newSpecimen()).id); return retry(); }, { note, busy: 'queueing a new specimen…', done: (r) => `New specimen queued first; ${done(r)}` }) }],
    };
  }
  if (e.code === 'no_specimen_known') {
    return { text: 'No run yet to take the specimen from: load a protocol (Run control) whose specimen to fill, then press New specimen again.' };
  }
  if (Array.isArray(e.details) && e.details.length) {
    const n = e.details.length;
    return { text: `The protocol has ${n} problem${n > 1 ? 's' : ''}:`, list: e.details.map(problemLine) };
  }
  if (e.code === 'busy') return { text: 'The daemon is busy with other checks. Try again in a moment.', fixes: [{ label: 'Try again', run: (b, note) => act(b, retry, { note, done }) }] };
  if (e.code === 'forbidden') return { text: `Your token may not do this (${e.message}).` };
  if (e.code === 'unauthenticated') return { text: 'The daemon no longer knows your token: log in again.' };
  return { text: e.field ? `${e.message} (field ${e.field})` : e.message };
}

// Run `request` for `btn`: busy while it runs, then the answer (`done(result)`) or the refusal
// beside the button. Returns the result, or undefined when refused.
async function act(btn, request, { busy = 'working…', done = () => 'Done.', after, note = noteFor(btn) } = {}) {
  const wasDisabled = btn.disabled;
  btn.disabled = true;
  btn.setAttribute('aria-busy', 'true');
  showNote(note, { text: busy, kind: 'busy' });
  try {
    const r = await request();
    showNote(note, { text: done(r) || 'Done.', kind: 'ok' });
    if (after) after(r);
    poll();
    return r;
  } catch (e) {
    const why = e instanceof ApiError ? describeRefusal(e, request, done)
      : e instanceof Refusal ? { text: e.message }
        : { text: `The daemon did not answer (${e.message}). Is it running? Use the hardware e-stop if the rig must stop.` };
    showNote(note, { ...why, kind: 'bad' });
    return undefined;
  } finally {
    btn.disabled = wasDisabled;
    btn.removeAttribute('aria-busy');
  }
}

// ---------- Log in ----------
async function login(token) {
  clearTimeout(S.loginRetry);
  S.token = token;
  try {
    const rig = await api('GET', '/api/v1/rig');
    localStorage.setItem('biax.token', token);
    S.rig = rig;
    S.me = rig.you;
    S.role = rig.you.role;
    $('#login').hidden = true;
    $('#app').hidden = false;
    $('#rigname').textContent = `— ${rig.name} (${rig.backend})`;
    // The twin models σy (plane strain): say so where it is shown.
    const sy = (rig.modelled || []).find((m) => m.quantity === 'stress_y_pa');
    if (sy) {
      const label = $('#sy').parentElement.querySelector('label');
      label.textContent = 'σy (modelled)';
      label.title = sy.how;
    }
    $('#who').textContent = `${rig.you.name} (${rig.you.role})`;
    $('#lz').textContent = (rig.geometry.lz_m * 1e3).toFixed(1);
    applyRole();
    initCharts();
    seedLiveEvents(rig.run);
    connect();
    loadProtocols();
    refreshRuns();
    setInterval(poll, 1000);
  } catch (e) {
    $('#login').hidden = false;
    $('#app').hidden = true;
    if (e.status === 503) {
      // The daemon is up but its rig has no sample yet (devices not powered, a link down):
      // say why, and try again until it has.
      say($('#loginerr'), `The rig is not ready: ${e.message}. Trying again every 2 s…`, true);
      S.loginRetry = setTimeout(() => login(token), 2000);
      return;
    }
    say($('#loginerr'), e.status === 401 ? 'That token is not known to this daemon.' : `Cannot reach the daemon: ${e.message}`, true);
  }
}

function applyRole() {
  const viewer = S.role === 'viewer';
  for (const b of $$('button.ctl')) {
    b.disabled = viewer;
    b.title = viewer ? 'Read-only: a viewer token cannot move, tare or start runs' : b.title;
  }
}

// ---------- E-stop (any page, Escape key; needs no token) ----------
async function estop() {
  try {
    await fetch('/api/v1/rig/estop', { method: 'POST' });
    showAlarm('EMERGENCY STOP: all plates stopped. Reset to continue.');
  } catch (e) {
    showAlarm(`E-stop request failed: ${e.message} — use the hardware button!`);
  }
}
function showAlarm(text) {
  const a = $('#alarm');
  a.hidden = false;
  a.textContent = text;
}
document.addEventListener('keydown', (ev) => {
  if (ev.key === 'Escape') {
    ev.preventDefault();
    estop();
  }
});

// ---------- Live stream ----------
function connect() {
  if (S.es) S.es.close();
  const es = new EventSource(`/api/v1/stream?rate_hz=${S.rate}&access_token=${encodeURIComponent(S.token)}`);
  S.es = es;
  es.addEventListener('open', () => { $('#conn').textContent = `live ${S.rate} Hz`; $('#conn').className = 'pill ok'; });
  es.addEventListener('error', () => { $('#conn').textContent = 'reconnecting'; $('#conn').className = 'pill bad'; });
  es.addEventListener('sample', (m) => onSample(JSON.parse(m.data)));
  es.addEventListener('run', (m) => onRun(JSON.parse(m.data).data));
  es.addEventListener('alarm', (m) => { const a = JSON.parse(m.data).data; showAlarm(`ALARM: ${a.message}`); addLiveEvent('alarm', a.message, true); });
  es.addEventListener('supervisor', (m) => { const v = JSON.parse(m.data).data; addLiveEvent('supervisor', v.reason || v.kind || JSON.stringify(v)); });
  // A fresh specimen filled (or the box emptied): the message says which, for the log.
  es.addEventListener('specimen', (m) => { const v = JSON.parse(m.data).data || {}; addLiveEvent('specimen', v.message || 'specimen changed'); });
  es.addEventListener('dropped', (m) => { $('#conn').textContent = `live (${JSON.parse(m.data).dropped} dropped)`; });
}

function push(arr, v) {
  arr.push(v);
  if (arr.length > MAX_POINTS) arr.shift();
}

// A reading to d decimals, without the "-0.00" of noise around zero.
function fixed(v, d) {
  const t = v.toFixed(d);
  return /^-0\.?0*$/.test(t) ? t.slice(1) : t;
}

function onSample(msg) {
  const s = msg.sample;
  S.last = s;
  $('#seq').textContent = `#${s.sequence}`;
  const d = s.derived;
  const L = S.live;
  push(L.t, s.time_s);
  push(L.sx, d.stress_x_pa / 1e3);
  push(L.sy, d.stress_y_pa / 1e3);
  push(L.sz, d.stress_z_pa / 1e3);
  s.axes.forEach((a, i) => push(L.p[i], a.position_m * 1e3));
  if (d.void_ratio != null && d.stress_x_pa > 1) {
    push(L.cls, livePhase(msg.run_id, d.stress_x_pa));
    push(L.sxe, d.stress_x_pa / 1e3);
    push(L.e, d.void_ratio);
  }
  $('#sx').textContent = fixed(d.stress_x_pa / 1e3, 2);
  $('#sy').textContent = fixed(d.stress_y_pa / 1e3, 2);
  $('#sz').textContent = fixed(d.stress_z_pa / 1e3, 2);
  $('#e').textContent = d.void_ratio == null ? '—' : d.void_ratio.toFixed(4);
  $('#lx').textContent = (d.lx_m * 1e3).toFixed(2);
  $('#ly').textContent = (d.ly_m * 1e3).toFixed(2);
  $('#lzbig').textContent = (d.lz_m * 1e3).toFixed(1);
  $('#vol').textContent = (d.volume_m3 * 1e6).toFixed(1);
  drawBox(s);
  if (!S.frozen) drawCharts();
}

function onRun(data) {
  if (data.state) {
    $('#runstate').textContent = `run ${data.run_id}: ${data.state}`;
    addLiveEvent('run', `run ${data.run_id ?? '—'}: ${data.state}${data.reason ? ` (${data.reason})` : ''}`, ['faulted', 'waiting'].includes(data.state));
    if (['done', 'aborted', 'faulted'].includes(data.state)) refreshRuns();
  }
  const ev = data.event;
  if (ev) {
    addLiveEvent(ev.kind === 'state_changed' ? 'state' : ev.kind || 'run', `run ${data.run_id}: ${eventText(ev)}`);
    if (ev.kind === 'step_started' && data.run_id === S.liveRun.id) Object.assign(S.liveRun, { path: ev.path, label: ev.label });
    if (ev.kind === 'state_changed') notePause(data.run_id, ev);
  }
}

// The stream sends the executor's own events (no message): put them in words.
function eventText(ev) {
  if (ev.message) return ev.message;
  if (ev.kind === 'state_changed') return `${ev.from} → ${ev.to}${ev.reason ? `: ${ev.reason}` : ''}`;
  if (ev.kind === 'step_started') return `step ${ev.index} (${ev.label ?? ''}) started`;
  if (ev.kind === 'step_finished') return `step ${ev.index} finished${ev.reason ? `: ${ev.reason}` : ''}`;
  return ev.reason || ev.kind;
}

// Why the active run is paused, from its state events: on the real rig a new specimen waits
// for the operator to fill the box and press Resume, and the operator must see that.
function notePause(runId, change) {
  if (change.to === 'paused') S.paused = { runId, reason: change.reason || '' };
  else if (S.paused && S.paused.runId === runId) S.paused = null;
  renderPaused(S.lastRun);
}

function renderPaused(run) {
  const paused = run && run.state === 'paused' ? run : null;
  const why = paused && S.paused && S.paused.runId === paused.id ? S.paused.reason : '';
  for (const el of $$('.paused-state')) {
    el.hidden = !paused;
    if (paused) el.querySelector('.what').textContent = `Run ${paused.id} is paused${why ? `: ${why}` : ''}.`;
  }
}

// The live events list: newest first, the last hundred.
function addLiveEvent(kind, text, bad = false, wall = null) {
  const ol = $('#liveevents');
  if (!ol) return;
  const li = document.createElement('li');
  li.className = `ev-${kind}${bad ? ' err' : ''}`;
  const at = document.createElement('time');
  at.textContent = (wall ? new Date(wall) : new Date()).toLocaleTimeString([], { hour12: false });
  const k = document.createElement('b');
  k.textContent = kind;
  li.append(at, ' ', k, ' ', text);
  ol.prepend(li);
  while (ol.children.length > 100) ol.lastChild.remove();
}

// Opened mid-run: the run's events so far, so the list does not start empty.
async function seedLiveEvents(run) {
  if (!run) return;
  try {
    const ev = await api('GET', `/api/v1/runs/${run.id}/events`);
    for (const e of ev.events.slice(-20)) addLiveEvent(e.kind, `run ${run.id}: ${e.message}`, false, e.wall_time);
    const last = ev.events.filter((e) => e.data && e.data.kind === 'state_changed').pop();
    if (last) notePause(run.id, last.data);
  } catch { /* the stream fills the list from now on */ }
}

// The phase of a live sample: the active run's current step (from the stream's step_started
// events, or the rig summary's step label), else "other" (no run: jogs, opening).
function livePhase(runId, sx) {
  const R = S.liveRun;
  const dir = direction(R.lastSx, sx);
  R.lastSx = sx;
  if (runId == null) return 'other';
  if (R.id !== runId) {
    // A new run, maybe on a new specimen: its E–σx curve starts afresh (the time charts keep
    // their history).
    for (const k of ['sxe', 'e', 'cls']) S.live[k].length = 0;
    loadLiveRun(runId);
  }
  const step = (R.path && stepAt(R.protocol, R.path)) || stepByLabel(R.protocol && R.protocol.steps, R.label);
  return phaseOf(step, dir);
}

async function loadLiveRun(id) {
  const R = S.liveRun;
  Object.assign(R, { id, protocol: null, path: null, label: null });
  try {
    const rec = await api('GET', `/api/v1/runs/${id}`);
    if (R.id === id) R.protocol = rec.start.protocol;
  } catch { /* phases by direction until it loads */ }
}

function drawBox(s) {
  const svg = $('#box');
  const pos = s.axes.map((a) => a.position_m * 1e3);
  const set = s.setpoints.map((a) => a.target_position_m * 1e3);
  const [xm, xp, ym, yp] = pos;
  const line = (x1, y1, x2, y2, cls, colour) =>
    `<line x1="${x1}" y1="${-y1}" x2="${x2}" y2="${-y2}" stroke="${colour}" stroke-width="${cls === 'ghost' ? 1 : 3}" ${cls === 'ghost' ? 'stroke-dasharray="3 2"' : ''}/>`;
  let g = `<rect x="${xm}" y="${-yp}" width="${xp - xm}" height="${yp - ym}" fill="#56B4E922" stroke="none"/>`;
  g += line(set[0], ym, set[0], yp, 'ghost', '#999') + line(set[1], ym, set[1], yp, 'ghost', '#999');
  g += line(xm, set[2], xp, set[2], 'ghost', '#999') + line(xm, set[3], xp, set[3], 'ghost', '#999');
  g += line(xm, ym - 4, xm, yp, 'plate', COLOURS[0]) + line(xp, ym, xp, yp + 4, 'plate', COLOURS[1]);
  g += line(xm - 4, ym, xp, ym, 'plate', COLOURS[2]) + line(xm, yp, xp + 4, yp, 'plate', COLOURS[3]);
  g += `<text x="-70" y="-66" font-size="6">${(xp - xm).toFixed(1)} × ${(yp - ym).toFixed(1)} mm</text>`;
  svg.innerHTML = g;
}

// ---------- Charts ----------
// Wheel zooms the x axis around the cursor; shift-drag (or a middle-button drag) pans it.
// Works on linear and log axes (it zooms in the axis' own space). Double-click resets (uPlot).
// A chart the operator has zoomed or panned keeps its x range while live data flows in
// (`u.keepX`), until a double-click resets it.
function wheelPanPlugin() {
  return {
    hooks: {
      setSelect: (u) => { if (u.select.width > 0) u.keepX = true; },
      ready: (u) => {
        u.over.addEventListener('dblclick', () => { u.keepX = false; });
        const over = u.over;
        const log = u.scales.x.distr === 3;
        const fwd = (v) => (log ? Math.log10(v) : v);
        const back = (v) => (log ? 10 ** v : v);
        over.addEventListener('wheel', (e) => {
          e.preventDefault();
          const { min, max } = u.scales.x;
          if (min == null || max == null) return;
          const at = fwd(u.posToVal(e.offsetX, 'x'));
          const k = e.deltaY < 0 ? 0.8 : 1.25;
          const lo = at - (at - fwd(min)) * k;
          const hi = at + (fwd(max) - at) * k;
          u.keepX = true;
          u.setScale('x', { min: back(lo), max: back(hi) });
        }, { passive: false });
        over.addEventListener('mousedown', (e) => {
          if (!(e.shiftKey || e.button === 1)) return;
          e.preventDefault();
          e.stopPropagation();
          const x0 = e.clientX;
          const { min, max } = u.scales.x;
          const span = fwd(max) - fwd(min);
          u.keepX = true;
          const move = (m) => {
            const d = ((m.clientX - x0) / over.clientWidth) * span;
            u.setScale('x', { min: back(fwd(min) - d), max: back(fwd(max) - d) });
          };
          const up = () => { window.removeEventListener('mousemove', move); window.removeEventListener('mouseup', up); };
          window.addEventListener('mousemove', move);
          window.addEventListener('mouseup', up);
        }, true);
      },
    },
  };
}

// ---------- Axis labels ----------
// uPlot's default labels round to 3 decimals and group thousands: a void ratio between
// 1.8440 and 1.8445 read "1.844" on every tick, and a log axis over 800–5000 kPa had one
// label. Here linear axes get as many decimals as their tick spacing needs (more until
// neighbours differ), and log axes get decades, 1-2-5 or plain steps, whatever gives 3+ labels.

function adjacentDistinct(labels) {
  return labels.every((l, i) => i === 0 || l === '' || l !== labels[i - 1]);
}

function minStep(splits) {
  let d = Infinity;
  for (let i = 1; i < splits.length; i++) if (splits[i] != null && splits[i - 1] != null) d = Math.min(d, Math.abs(splits[i] - splits[i - 1]));
  return Number.isFinite(d) && d > 0 ? d : 1;
}

// Labels for a linear axis: fixed decimals from the spacing; exponent form far from 1.
function linearLabels(splits) {
  const big = Math.max(0, ...splits.filter((v) => v != null).map(Math.abs));
  const expo = big >= 1e6 || (big > 0 && big < 1e-3);
  const step = minStep(splits);
  let d = expo ? 0 : Math.max(0, Math.ceil(-Math.log10(step) - 1e-9));
  for (; d <= 15; d++) {
    const labels = splits.map((v) => {
      if (v == null) return '';
      const t = expo ? (v === 0 ? '0' : v.toExponential(d)) : v.toFixed(d);
      return /^-0(\.0*)?$/.test(t) ? t.slice(1) : t; // no "-0.00"
    });
    // Exact too: a tick at 2.25 must not read "2.3".
    const exact = splits.every((v, i) => v == null || Math.abs(Number(labels[i]) - v) <= step * 1e-3);
    if (exact && adjacentDistinct(labels)) return labels;
  }
  return splits.map((v) => (v == null ? '' : String(v)));
}

// The shortest exact form of a (nice) number: 0.01, 10, 2500, 1e-11.
function shortest(v) {
  if (v == null) return '';
  for (let p = 1; p <= 15; p++) {
    const t = Number(v.toPrecision(p));
    if (Math.abs(t - v) <= 1e-9 * Math.abs(v)) return String(t);
  }
  return String(v);
}

// Decades and 1-2-5 steps read best in their shortest form (0.01, 0.1, 1, 10); the even
// steps of a narrow log axis as a linear one's (20.08, 20.10, 20.12).
function logLabels(splits) {
  const oneDigit = splits.every((v) => v == null || Math.abs(Number(v.toPrecision(1)) - v) <= 1e-9 * Math.abs(v));
  const labels = oneDigit ? splits.map(shortest) : linearLabels(splits);
  return adjacentDistinct(labels) ? labels : linearLabels(splits);
}

// Tick positions on a log axis within [min, max].
function logSplits(u, axisIdx, min, max) {
  if (!(min > 0 && max > min)) return min > 0 ? [min] : [];
  const lo = Math.floor(Math.log10(min)) - 1;
  const hi = Math.ceil(Math.log10(max)) + 1;
  const inside = (v) => v >= min * (1 - 1e-9) && v <= max * (1 + 1e-9);
  const seq = (mults) => {
    const out = [];
    for (let k = lo; k <= hi; k++) for (const m of mults) { const v = Number(`${m}e${k}`); if (inside(v)) out.push(v); }
    return out;
  };
  const decades = seq([1]);
  if (decades.length >= 3) return decades.length > 8 ? decades.filter((_, i) => i % 2 === 0) : decades;
  for (const mults of [[1, 2, 5], [1, 2, 3, 4, 5, 6, 7, 8, 9]]) {
    const s = seq(mults);
    if (s.length >= 3 && s.length <= 10) return s;
  }
  return niceLinear(min, max);
}

// Evenly spaced round numbers (1, 2, 2.5, 5 × 10^k) in [min, max], three to six of them.
function niceLinear(min, max) {
  const raw = (max - min) / 5;
  const p = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * p).find((st) => st >= raw);
  const out = [];
  for (let v = Math.ceil(min / step) * step; v <= max + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
  return out;
}

// Log scale range: the data plus a little, not snapped to whole decades (uPlot's default),
// so a narrow range fills the chart.
function logRange(u, min, max) {
  if (!(min > 0)) return [0.1, 1];
  if (!(max > min)) return [min / 1.5, min * 1.5];
  const pad = (Math.log10(max) - Math.log10(min)) * 0.05;
  return [min / 10 ** pad, max * 10 ** pad];
}

// What each chart's axes say, for the browser tests (and curious eyes): chart → axis → labels.
window.__biaxTicks = {};
window.__biaxSplits = {};

function axisOpts(chart, idx, label, log) {
  const values = (u, splits) => {
    const labels = (log ? logLabels : linearLabels)(splits);
    (window.__biaxTicks[chart] ||= [])[idx] = labels;
    (window.__biaxSplits[chart] ||= [])[idx] = splits;
    return labels;
  };
  const a = { label, values };
  if (log) Object.assign(a, { splits: logSplits, filter: (u, splits) => splits });
  // Wide enough for the longest label (a void ratio with five decimals).
  if (idx > 0) a.size = (u, vals) => Math.max(50, 22 + 8 * Math.max(0, ...(vals || []).map((v) => String(v).length)));
  return a;
}

function logScale() {
  return { time: false, distr: 3, log: 10, range: logRange };
}

function chartOpts(el, name, title, series, { xlog = false, points = false, colours = COLOURS } = {}) {
  const width = Math.max(300, el.clientWidth || 420);
  return {
    width,
    height: 240,
    title: '',
    plugins: [wheelPanPlugin()],
    scales: { x: xlog ? logScale() : { time: false } },
    axes: [axisOpts(name, 0, title[0], xlog), axisOpts(name, 1, title[1], false)],
    series: [{}, ...series.map((s, i) => {
      const o = typeof s === 'string' ? { label: s } : s;
      const colour = o.colour || colours[i % colours.length];
      return {
        label: o.label,
        show: o.show !== false,
        stroke: colour,
        width: 2,
        ...(points ? { paths: () => null, points: { show: true, size: 4, fill: colour, stroke: colour } } : {}),
      };
    })],
  };
}

// ---------- What the rig was doing: loading, unloading, hold ----------
// Samples carry no step; the run's step_started events (time, path into the protocol) and
// the protocol say which step each sample belongs to, and its kind says the phase.
const PHASES = [
  { key: 'loading', label: 'loading', colour: '#0072B2' },
  { key: 'unloading', label: 'unloading', colour: '#D55E00' },
  { key: 'hold', label: 'hold', colour: '#009E73' },
  // Approach noise (0.01–0.2 kPa) and moves take half a log axis: shown only on request.
  { key: 'approach', label: 'approach', colour: '#999999', extra: true },
  { key: 'other', label: 'moves, no run', colour: '#CC79A7', extra: true },
];
const EXTRA_PHASES = new Set(PHASES.filter((p) => p.extra).map((p) => p.key));

// The step object at a path such as "steps[2]" or "steps[1].repeat.steps[0]".
function stepAt(protocol, path) {
  let node = protocol;
  for (const m of String(path || '').matchAll(/(\w+)(?:\[(\d+)\])?/g)) {
    if (node == null) return null;
    node = node[m[1]] ?? (node.repeat && node.repeat[m[1]]);
    if (node != null && m[2] !== undefined) node = node[Number(m[2])];
  }
  return node && typeof node === 'object' && !Array.isArray(node) ? node : null;
}

// The first step with this label (the rig summary names the step only by label).
function stepByLabel(steps, label) {
  for (const st of steps || []) {
    if (st.label === label) return st;
    const inner = st.repeat && stepByLabel(st.repeat.steps, label);
    if (inner) return inner;
  }
  return null;
}

// A step's phase; mixed paths by the direction σx is going. A sample whose step is not known
// (yet) is "other", not guessed: a stray point at a few Pa would stretch the log axis.
function phaseOf(step, dir) {
  if (!step) return 'other';
  if (step.approach) return 'approach';
  if (step.compact) return 'loading';
  if (step.unload) return 'unloading';
  if (step.hold) return 'hold';
  // Moves and filling a new specimen (plates home, tare, fill) compact nothing.
  if (step.move || step.move_to || step.new_specimen) return 'other';
  return dir > 0 ? 'loading' : dir < 0 ? 'unloading' : 'hold';
}

// Direction of σx between two samples, ignoring noise below 0.2 % (or 5 Pa).
function direction(prev, cur) {
  if (prev == null) return 0;
  const eps = Math.max(5, Math.abs(prev) * 0.002);
  return cur - prev > eps ? 1 : prev - cur > eps ? -1 : 0;
}

// uPlot data for an E–σx chart: one series per phase (null elsewhere), sorted by σx; the
// approach and moves are left out unless the operator asks for everything.
// The compaction view also starts the log axis at the first loading stress: the unloading
// tail down to a few Pa is as uninformative as the approach.
function phaseData(points, all = S.showAll) {
  let ps = points.filter((p) => all || !EXTRA_PHASES.has(p.cls));
  const loads = ps.filter((p) => p.cls === 'loading');
  if (!all && loads.length) {
    const x0 = Math.min(...loads.map((p) => p.x));
    ps = ps.filter((p) => p.x >= x0);
  }
  ps.sort((a, b) => a.x - b.x);
  return [ps.map((p) => p.x), ...PHASES.map((ph) => ps.map((p) => (p.cls === ph.key ? p.y : null)))];
}

function phaseChart(el, name, points) {
  el.innerHTML = '';
  const series = PHASES.map((ph) => ({ label: ph.label, colour: ph.colour, show: S.showAll || !ph.extra }));
  return new uPlot(chartOpts(el, name, ['σx (kPa)', 'E'], series, { xlog: true, points: true }), phaseData(points), el);
}

// The live E–σx points, one object each (the live arrays keep the order they came in).
function livePoints() {
  const L = S.live;
  return L.sxe.map((x, i) => ({ x, y: L.e[i], cls: L.cls[i] }));
}

// The "show approach and moves" box: the E–σx charts again, with or without them.
function rebuildPhaseCharts() {
  S.charts.evs = phaseChart($('#c-evs'), 'evs', livePoints());
  if (S.runPoints && !$('#rundetail').hidden) S.charts.run = phaseChart($('#c-run'), 'run', S.runPoints);
}

function initCharts() {
  const mk = (id, name, title, series) => {
    const el = document.getElementById(id);
    el.innerHTML = '';
    const data = [[], ...series.map(() => [])];
    return new uPlot(chartOpts(el, name, title, series), data, el);
  };
  S.charts.stress = mk('c-stress', 'stress', ['t (s)', 'kPa'], ['σx', 'σy', 'σz']);
  S.charts.pos = mk('c-pos', 'pos', ['t (s)', 'mm'], PLATES);
  S.charts.evs = phaseChart($('#c-evs'), 'evs', []);
  window.addEventListener('resize', () => {
    for (const c of Object.values(S.charts)) {
      const el = c.root.parentElement;
      if (el && el.clientWidth) c.setSize({ width: el.clientWidth, height: 240 });
    }
  });
}

let lastDraw = 0;
function drawCharts() {
  const now = performance.now();
  if (now - lastDraw < 1000 / Math.max(S.rate, 1)) return;
  lastDraw = now;
  const L = S.live;
  const t0 = L.t.length ? L.t[0] : 0;
  const t = L.t.map((x) => x - t0);
  const set = (c, data) => c.setData(data, !c.keepX);
  set(S.charts.stress, [t, L.sx, L.sy, L.sz]);
  set(S.charts.pos, [t, ...L.p]);
  set(S.charts.evs, phaseData(livePoints()));
}

// ---------- Polling the rig summary (supervisor, control holder, run) ----------
async function poll() {
  try {
    const rig = await api('GET', '/api/v1/rig');
    S.rig = rig;
    const sup = rig.supervisor.state;
    const el = $('#supervisor');
    el.textContent = sup === 'armed' ? 'supervisor armed'
      : sup === 'tripped' ? `TRIPPED: ${rig.supervisor.reason}`
      : sup === 'not_ready' ? `NOT READY: ${rig.supervisor.reason}`
      // Reset with a load cell over range: only opening the box (jogging outward) is allowed.
      : sup === 'overloaded' ? `OVERLOADED: ${rig.supervisor.reason}`
      : 'E-STOPPED';
    el.title = el.textContent;
    el.className = sup === 'armed' ? 'pill ok' : 'pill bad';
    if (sup === 'armed') $('#alarm').hidden = true;
    $('#holder').textContent = rig.control ? `${rig.control.holder} (${rig.control.expires_in_s} s left)` : 'nobody';
    const run = rig.run;
    $('#runstate').textContent = run ? `run ${run.id}: ${run.state}` : (rig.queue_waiting ? `${rig.queue.length} queued, waiting` : rig.queue.length ? `${rig.queue.length} queued` : 'no run');
    $('#runstate').title = rig.queue_waiting || '';
    $('#runstate').className = run ? 'pill ok' : rig.queue_waiting ? 'pill bad' : 'pill';
    $('#activerun').textContent = run ? `run ${run.id} — ${run.state}, step ${run.step ?? '—'} ${run.step_label ?? ''}, ${run.samples_recorded} samples` : 'none';
    showStep(run);
    renderPaused(run);
    if (run && run.id === S.liveRun.id && run.step_label !== S.liveRun.label) Object.assign(S.liveRun, { label: run.step_label, path: null });
    S.lastRun = run;
    renderLinks(rig.links || []);
    renderSpecimen(rig.specimen);
    renderLoopHealth(rig.loop_health);
    renderClock(rig.clock);
  } catch (e) {
    $('#supervisor').textContent = `daemon: ${e.message}`;
    $('#supervisor').className = 'pill bad';
  }
}

// The step label in one line (the full text on hover): long labels wrapped to five lines.
function showStep(run) {
  const el = $('#step');
  const text = run && run.step_label ? run.step_label : '—';
  el.textContent = text;
  el.title = run && run.step != null ? `step ${run.step}: ${text}` : text;
}

// What is in the box (GET /rig's `specimen`, when the daemon reports it): an operator about to
// start a run needs to know whether the powder was already compacted.
function renderSpecimen(sp) {
  for (const el of $$('.specimen-state')) {
    if (sp === undefined) { el.hidden = true; continue; }
    el.hidden = false;
    const used = sp && sp.runs_since_filled >= 1;
    el.classList.toggle('warn', !!used || sp === null);
    const what = sp === null ? 'Specimen in the box: none (the box is empty).'
      : `Specimen in the box: ${sp.summary || `${sp.name}${sp.filled_by_run != null ? ` (filled by run ${sp.filled_by_run})` : ''}`}.`;
    const warn = used ? ` Already compacted by ${sp.runs_since_filled} run${sp.runs_since_filled > 1 ? 's' : ''} — New specimen?` : '';
    el.querySelector('.what').textContent = what + warn;
  }
}

// A stalled control loop makes every sample in the stall late and the supervisor blind:
// the daemon's message says how long and why it matters, in a banner until it clears.
function renderLoopHealth(h) {
  const el = $('#loopwarn');
  const msg = h && h.message;
  el.hidden = !msg;
  if (msg) el.textContent = `${/control loop/i.test(msg) ? '' : 'Control loop: '}${msg}${h.stalls ? ` (${h.stalls} stall${h.stalls > 1 ? 's' : ''}${h.last_stall_s != null ? `, last ${h.last_stall_s.toFixed(2)} s long` : ''}${h.last_stall_ago_s != null ? `, ${fmtDuration(h.last_stall_ago_s)} ago` : ''})` : ''}`;
}

// The twin's own clock: rig time is simulated time; its pace against the wall clock, so an
// operator knows a slow twin is slow, not stuck (the real rig and the simulator show nothing).
function renderClock(c) {
  const el = $('#clock');
  el.hidden = !c || c.kind !== 'twin';
  if (el.hidden) return;
  const pace = c.rig_time_per_wall_time;
  el.textContent = `twin clock ×${pace >= 0.095 ? pace.toFixed(2) : pace.toPrecision(2)}`;
  el.className = pace < 0.999 ? 'pill warn' : 'pill ok';
  el.title = pace < 0.999
    ? `The twin simulates its specimen slower than real time: ${pace.toFixed(3)} s of rig time per second; the plates move only as far as the specimen has been simulated.`
    : 'The twin keeps up with real time (rig time is simulated time).';
}

// "4 min 05 s", "37.2 s", "1 h 02 min".
function fmtDuration(s) {
  if (!(s >= 0)) return '—';
  if (s < 60) return `${s.toFixed(s < 10 ? 1 : 0)} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${String(Math.floor(s % 60)).padStart(2, '0')} s`;
  return `${Math.floor(s / 3600)} h ${String(Math.floor((s % 3600) / 60)).padStart(2, '0')} min`;
}

// The real backend's Modbus links: one row each, so an operator sees which line went quiet.
function renderLinks(links) {
  $('#links').hidden = links.length === 0;
  const body = $('#linkrows');
  body.replaceChildren(...links.map((l) => {
    const tr = document.createElement('tr');
    tr.dataset.link = l.name;
    const f = l.last_failure;
    const cells = [
      l.name,
      l.link,
      l.connected ? 'up' : 'down',
      f ? `${f.at.slice(11, 23)} ${f.kind}: ${f.message}` : '—',
      l.answered,
      l.exceptions,
      l.timeouts,
      l.garbled,
      l.refused ? `${l.disconnects} (+${l.refused} refused)` : l.disconnects,
      l.reconnects,
      l.recent_round_trip_us == null ? '—' : `${(l.recent_round_trip_us / 1000).toFixed(2)} ms recent, ${(l.last_round_trip_us / 1000).toFixed(2)} ms last`,
      l.devices.map((d) => `${d.unit}: ${d.device}`).join(', '),
    ];
    cells.forEach((c, i) => {
      const td = document.createElement('td');
      if (i === 2) {
        const pill = document.createElement('span');
        pill.className = l.connected ? 'pill ok' : 'pill bad';
        pill.textContent = c;
        td.append(pill);
      } else {
        td.textContent = String(c);
      }
      tr.append(td);
    });
    return tr;
  }));
}

// ---------- Protocol form from the JSON Schema ----------
function resolve(schema, node) {
  while (node && node.$ref) node = schema.$defs[node.$ref.replace('#/$defs/', '')];
  return node || {};
}

function typeOf(node) {
  const t = node.type;
  if (Array.isArray(t)) return t.find((x) => x !== 'null');
  return t;
}

function renderForm(schema, node, value, path, onChange, required = true) {
  node = resolve(schema, node);
  const t = typeOf(node);
  if (t === 'object' && node.properties) {
    const fs = document.createElement('fieldset');
    const legend = document.createElement('legend');
    legend.textContent = path.split('.').pop() || 'protocol';
    fs.appendChild(legend);
    const req = new Set(node.required || []);
    for (const [k, sub] of Object.entries(node.properties)) {
      const child = renderForm(schema, sub, value ? value[k] : undefined, path ? `${path}.${k}` : k, (v) => {
        value = value || {};
        if (v === undefined) delete value[k]; else value[k] = v;
        onChange(value);
      }, req.has(k));
      fs.appendChild(child);
    }
    return fs;
  }
  const label = document.createElement('label');
  const name = document.createElement('span');
  name.textContent = path.split('.').pop();
  if (required) name.classList.add('req');
  if (node.description) label.title = node.description;
  label.appendChild(name);
  let input;
  if (t === 'number' || t === 'integer') {
    input = document.createElement('input');
    input.type = 'number';
    input.step = 'any';
    input.value = value ?? '';
    input.required = required;
    input.addEventListener('change', () => onChange(input.value === '' ? undefined : Number(input.value)));
  } else if (t === 'boolean') {
    input = document.createElement('input');
    input.type = 'checkbox';
    input.checked = !!value;
    input.addEventListener('change', () => onChange(input.checked));
  } else if (t === 'string' && !node.enum && !node.oneOf) {
    input = document.createElement('input');
    input.value = value ?? '';
    input.required = required;
    input.addEventListener('change', () => onChange(input.value === '' && !required ? undefined : input.value));
  } else {
    // Arrays, tagged unions, enums: edit as JSON in place.
    input = document.createElement('textarea');
    input.rows = Array.isArray(value) ? Math.min(8, 2 + value.length) : 2;
    input.value = value === undefined ? '' : JSON.stringify(value);
    input.addEventListener('change', () => {
      try {
        onChange(input.value.trim() === '' ? undefined : JSON.parse(input.value));
        input.classList.remove('err');
      } catch { input.classList.add('err'); }
    });
  }
  input.setAttribute('aria-label', path);
  input.dataset.path = path;
  label.appendChild(input);
  return label;
}

function showProtocol(p) {
  S.protocol = p;
  $('#protojson').value = JSON.stringify(p, null, 2);
  const form = $('#protoform');
  form.innerHTML = '';
  form.appendChild(renderForm(S.schema, S.schema, p, '', (v) => {
    S.protocol = v;
    $('#protojson').value = JSON.stringify(v, null, 2);
  }));
}

// The protocol list; `keep` leaves the editor as it is (after saving what is in it).
async function loadProtocols(keep = false) {
  S.schema = await api('GET', '/api/v1/protocols/schema');
  const list = await api('GET', '/api/v1/protocols');
  const sel = $('#protolist');
  sel.innerHTML = '';
  S.protocols = list.items;
  list.items.forEach((it, i) => {
    const o = document.createElement('option');
    o.value = i;
    o.textContent = `${it.name} (${it.source})`;
    sel.appendChild(o);
  });
  sel.onchange = () => showProtocol(structuredClone(S.protocols[sel.value].protocol));
  if (!keep) showProtocol(structuredClone(list.items[0].protocol));
}

function currentProtocol() {
  try {
    return JSON.parse($('#protojson').value);
  } catch (e) {
    throw new Refusal(`The protocol JSON does not parse: ${e.message}`);
  }
}

// The protocol in the editor as the body of a request; a JSON that does not parse is
// refused here, in the same note as the daemon's refusals.
function protocolBody() {
  return currentProtocol();
}

// ---------- Runs ----------
// How long a run took: the daemon's duration_s when it gives one, else from its timestamps;
// "running" while it runs.
function runDuration(r) {
  if (r.state === 'running' || r.state === 'paused') return r.state;
  if (r.duration_s != null) return fmtDuration(r.duration_s);
  if (r.started_at && r.stopped_at) return fmtDuration((Date.parse(r.stopped_at) - Date.parse(r.started_at)) / 1e3);
  return '—';
}

function runRow(r) {
  const tr = document.createElement('tr');
  tr.dataset.id = r.id;
  const cells = [null, r.id, r.name, r.state, r.backend || '—', r.rig || '—', r.specimen_powder || '', r.sample_count, runDuration(r), (r.created_at || '').replace('T', ' ').slice(0, 19)];
  cells.forEach((c, i) => {
    const td = document.createElement('td');
    if (i === 0) td.innerHTML = `<input type="checkbox" aria-label="select run ${r.id}" data-id="${r.id}">`;
    else td.textContent = String(c);
    tr.append(td);
  });
  tr.children[4].className = `backend ${r.backend || ''}`;
  // Long rig and powder names are cut to one line; the full text on hover.
  for (const i of [5, 6]) { tr.children[i].classList.add('clip'); tr.children[i].title = tr.children[i].textContent; }
  tr.addEventListener('click', (ev) => { if (ev.target.tagName !== 'INPUT') showRun(r.id); });
  return tr;
}

async function refreshRuns() {
  const q = new URLSearchParams();
  if ($('#fstate').value) q.set('state', $('#fstate').value);
  if ($('#ftag').value) q.set('tag', $('#ftag').value);
  if ($('#fspec').value) q.set('specimen', $('#fspec').value);
  q.set('limit', '100');
  const tb = $('#runtable tbody');
  try {
    const page = await api('GET', `/api/v1/runs?${q}`);
    // Keep what the operator ticked across refreshes.
    const ticked = new Set($$('#runtable input:checked').map((c) => c.dataset.id));
    tb.replaceChildren(...page.items.map(runRow));
    for (const c of $$('#runtable input[type=checkbox]')) c.checked = ticked.has(c.dataset.id);
  } catch (e) {
    tb.innerHTML = '<tr><td colspan="10" class="err"></td></tr>';
    $('#runtable tbody td').textContent = e.message;
  }
}

// Which step each sample belongs to: the last step_started at or before its time.
function stepTimeline(events, protocol) {
  return events
    .filter((e) => e.kind === 'step_started')
    .map((e) => ({ t: e.time_s, step: stepAt(protocol, e.data && e.data.path) || stepByLabel(protocol && protocol.steps, e.data && e.data.label) }))
    .sort((a, b) => a.t - b.t);
}

// A stored run's E–σx points, each with its phase.
function runPoints(samples, timeline) {
  const pts = [];
  let k = -1;
  let prev = null;
  for (const s of samples) {
    while (k + 1 < timeline.length && timeline[k + 1].t <= s.time_s) k++;
    const d = s.derived;
    const dir = direction(prev, d.stress_x_pa);
    prev = d.stress_x_pa;
    if (d.void_ratio == null || !(d.stress_x_pa > 1)) continue;
    pts.push({ x: d.stress_x_pa / 1e3, y: d.void_ratio, cls: k < 0 ? 'other' : phaseOf(timeline[k].step, dir) });
  }
  return pts;
}

async function runCurve(id) {
  const rec = await api('GET', `/api/v1/runs/${id}`);
  const every = Math.max(1, Math.ceil(rec.sample_count / 2000));
  const data = await api('GET', `/api/v1/runs/${id}/samples?format=json&every=${every}`);
  const protocol = rec.start && rec.start.protocol;
  const points = runPoints(data.samples, stepTimeline(data.events || [], protocol));
  const t0 = data.samples.length ? data.samples[0].time_s : null;
  return { rec, points, t0, events: data.events || [] };
}

// A value for the specimen list: numbers as they are, objects as key = value.
function flatten(obj, prefix = '', out = []) {
  for (const [k, v] of Object.entries(obj || {})) {
    const key = prefix ? `${prefix}.${k}` : k;
    if (v == null) continue;
    if (typeof v === 'object' && !Array.isArray(v)) flatten(v, key, out);
    else out.push([key, Array.isArray(v) ? v.join(', ') : String(v) || '—']);
  }
  return out;
}

// The specimen and the run's provenance as a key/value list (nothing cut off), and the
// protocol in full below it.
function renderRunSpec(rec) {
  const st = rec.start || {};
  const rows = flatten({ ...st.specimen, operator: st.operator, backend: st.backend, rig: rec.rig ?? st.rig, calibrations: st.calibration_ids });
  const dl = $('#rdspec');
  dl.replaceChildren(...rows.flatMap(([k, v]) => {
    const dt = document.createElement('dt');
    dt.textContent = k;
    const dd = document.createElement('dd');
    dd.textContent = v;
    return [dt, dd];
  }));
  $('#rdproto').textContent = JSON.stringify(st.protocol, null, 2);
}

// One event: time into the run (the daemon's t_run_s, else from the first sample), then the
// wall-clock time and the daemon's clock.
function eventItem(e, t0) {
  const li = document.createElement('li');
  const tRun = e.t_run_s ?? (t0 != null ? e.time_s - t0 : null);
  const rel = document.createElement('span');
  rel.className = 'trun';
  rel.textContent = tRun == null ? '—' : `+${fmtDuration(Math.max(0, tRun))}`;
  const abs = document.createElement('time');
  abs.className = 'abs muted';
  abs.textContent = `${e.wall_time ? e.wall_time.slice(11, 23) : ''} (t = ${e.time_s.toFixed(2)} s)`;
  li.append(rel, ' ', abs, ' ', `${e.kind}: ${e.message}`);
  return li;
}

async function showRun(id) {
  const box = $('#rundetail');
  box.hidden = false;
  S.selectedRun = id;
  const { rec, points, t0 } = await runCurve(id);
  $('#rdtitle').textContent = `Run ${id}: ${rec.start.name} — ${rec.state}${rec.stop ? ` (${rec.stop.reason})` : ''}`;
  renderRunSpec(rec);
  const ev = await api('GET', `/api/v1/runs/${id}/events`);
  $('#rdevents').replaceChildren(...ev.events.map((e) => eventItem(e, t0)));
  S.runPoints = points;
  S.charts.run = phaseChart($('#c-run'), 'run', points);
  // An empty chart with made-up axes says less than a sentence.
  $('#c-run').hidden = points.length === 0;
  $('#c-run-empty').hidden = points.length > 0;
}

async function download(format) {
  const id = S.selectedRun;
  const r = await api('GET', `/api/v1/runs/${id}/samples?format=${format}`, undefined, true);
  const blob = await r.blob();
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = `run-${id}.${format}`;
  document.body.appendChild(a);
  a.click();
  a.remove();
  return a.download;
}

// The loading branch of a run (compaction samples, by σx): the branch the paper compares.
function loadingBranch(c) {
  const ps = c.points.filter((p) => p.cls === 'loading').sort((a, b) => a.x - b.x);
  return { ...c, xs: ps.map((p) => p.x), ys: ps.map((p) => p.y) };
}

function selectedIds() {
  return $$('#runtable input[type=checkbox]:checked').map((c) => Number(c.dataset.id));
}

// Overlay E(σx) of several runs' loading branches; optionally shift each curve in E by the
// history offset of the server's analysis (GET /api/v1/analysis: E − E_ref at high pressure,
// against the first run of the same powder — the paper: the preparation history shifts E by
// an offset), so that the dashboard shows the numbers the analysis reports.
async function compare() {
  const ids = selectedIds();
  const note = $('#cmpnote');
  if (ids.length < 2) throw new Refusal('Select at least two runs to compare.');
  $('#comparebox').hidden = false;
  const all = (await Promise.all(ids.map(runCurve))).map(loadingBranch);
  const empty = all.filter((c) => c.xs.length < 2);
  const curves = all.filter((c) => c.xs.length >= 2);
  const notes = empty.length ? [`no compaction data in run ${empty.map((c) => c.rec.id).join(', ')}`] : [];
  const wanted = $('#align').checked;
  const aligned = wanted && curves.length >= 2 ? await historyOffsets(curves.map((c) => c.rec.id)) : null;
  const shifted = curves.map((c) => {
    const h = aligned && aligned.byRun.get(c.rec.id);
    const off = h ? -h.offset : 0;
    return { ...c, off, h, ys: c.ys.map((y) => y + off) };
  });
  drawCompare(shifted);
  let bad = empty.length > 0;
  if (wanted && curves.length < 2) {
    notes.unshift('not aligned: fewer than two runs with compaction data');
    bad = true;
  } else if (wanted && aligned.error) {
    notes.unshift(`not aligned: ${aligned.error}`);
    bad = true;
  } else if (wanted) {
    const alone = shifted.filter((c) => !c.h && !aligned.references.has(c.rec.id));
    const moved = shifted.filter((c) => c.h);
    notes.unshift(moved.length
      ? `E offsets of the analysis, aligned on the reference run: ${moved.map((c) => `run ${c.rec.id} ${c.off >= 0 ? '+' : ''}${c.off.toFixed(4)} ± ${c.h.offset_se.toFixed(4)} (against ${c.h.reference}, constant above ${c.h.constant_above_pa == null ? '—' : `${(c.h.constant_above_pa / 1e3).toPrecision(3)} kPa`})`).join(', ')}`
      : 'not aligned: the analysis found no history offset (no two runs of one powder with a common stress range)');
    if (alone.length) notes.push(`not aligned (no offset in the analysis): run ${alone.map((c) => c.rec.id).join(', ')}`);
    bad = bad || moved.length === 0;
  } else {
    notes.unshift(`${curves.length} runs (loading branches), no alignment.`);
  }
  say(note, notes.join('; '), bad);
  return `${curves.length} runs compared (below).`;
}

// The server's history offsets of runs `ids`, by run: { byRun: Map(run → HistoryOffset),
// references: Set(run) }, or { error } saying why the analysis gave none.
async function historyOffsets(ids) {
  let r;
  try {
    r = await api('GET', `/api/v1/analysis?${new URLSearchParams({ runs: ids.join(',') })}`);
  } catch (e) {
    if (e instanceof ApiError) return { error: e.message };
    throw e;
  }
  const runOf = new Map(r.curves.map((c) => [c.label, c.run]));
  const byRun = new Map(r.history.map((h) => [runOf.get(h.curve), h]));
  const references = new Set(r.history.map((h) => runOf.get(h.reference)));
  return { byRun, references };
}

function drawCompare(curves) {
  // One x axis for all: the union of stresses; each series has values only at its own points.
  const all = [...new Set(curves.flatMap((c) => c.xs))].sort((a, b) => a - b);
  const index = new Map(all.map((x, i) => [x, i]));
  const series = curves.map((c) => {
    const ys = new Array(all.length).fill(null);
    c.xs.forEach((x, i) => { ys[index.get(x)] = c.ys[i]; });
    return ys;
  });
  const el = $('#c-cmp');
  el.innerHTML = '';
  S.charts.cmp = new uPlot(chartOpts(el, 'cmp', ['σx (kPa)', 'E'], curves.map((c) => `run ${c.rec.id}: ${c.rec.start.name}`), { xlog: true, points: true }), [all, ...series], el);
}

// The paper's evaluation of the selected runs (GET /api/v1/analysis): the r-rescaled
// derivatives on one log–log chart with the fitted relation, and the numbers beside it.
async function analyse() {
  const ids = selectedIds();
  if (ids.length < 1) throw new Refusal('Select at least one run (two or more for a collapse score).');
  $('#analysisbox').hidden = false;
  const q = new URLSearchParams({ runs: ids.join(','), family: $('#afamily').value, bandwidth_decades: $('#abandwidth').value || '0.2' });
  const minKpa = Number($('#aminstress').value);
  if (minKpa > 0) q.set('min_stress_pa', String(minKpa * 1e3));
  const r = await api('GET', `/api/v1/analysis?${q}`);
  S.analysis = r;
  // One x axis for all: the union of the curves' stresses (kPa); each series has values only
  // at its own points. The fit is drawn along the first curve's points.
  const curves = r.curves.map((c) => c.derivative.filter((p) => p.scaled_compressibility > 0));
  const all = [...new Set(curves.flatMap((ps) => ps.map((p) => p.scaled_stress / 1e3)))].sort((a, b) => a - b);
  const index = new Map(all.map((x, i) => [x, i]));
  const series = curves.map((ps) => {
    const ys = new Array(all.length).fill(null);
    for (const p of ps) ys[index.get(p.scaled_stress / 1e3)] = p.scaled_compressibility;
    return ys;
  });
  const names = r.curves.map((c) => `${c.label}${c.preparation ? ` (${c.preparation})` : ''}`);
  if (r.fit && curves.length) {
    const ys = new Array(all.length).fill(null);
    for (const p of curves[0]) if (p.fitted_scaled_compressibility != null) ys[index.get(p.scaled_stress / 1e3)] = p.fitted_scaled_compressibility;
    series.push(ys);
    names.push(`fit (${r.fit.family})`);
  }
  const el = $('#c-ana');
  el.innerHTML = '';
  const opts = chartOpts(el, 'ana', ['σx (kPa)', 'r·(−dE/dσ) (m/Pa)'], names, { xlog: true });
  opts.scales.y = logScale();
  opts.axes[1] = axisOpts('ana', 1, 'r·(−dE/dσ) (m/Pa)', true);
  opts.series.forEach((s) => { if (s.label) s.spanGaps = true; });
  // Draw the fit dashed.
  if (r.fit) Object.assign(opts.series[opts.series.length - 1], { stroke: '#000', dash: [8, 5] });
  S.charts.ana = new uPlot(opts, [all, ...series], el);

  const rows = [];
  const e3 = (v) => (v == null ? '—' : Number(v).toExponential(3));
  const score = (name, c) => [name, c ? `${c.score.toFixed(3)} (threshold ${c.threshold}, noise floor ${c.noise_floor.toFixed(3)}): ${c.verdict.replace('_', ' ')}` : '—'];
  rows.push(score('collapse score, raw −dE/dσ', r.raw_collapse));
  rows.push(score('collapse score, r-rescaled', r.collapse));
  if (r.collapse_note) rows.push(['collapse', r.collapse_note]);
  if (r.fit) {
    rows.push(['λ (m)', `${e3(r.fit.lambda_m.value)}  [95 %: ${e3(r.fit.lambda_m.ci_low)} – ${e3(r.fit.lambda_m.ci_high)}]`]);
    rows.push(['σ_l (Pa)', `${e3(r.fit.sigma_l_pa.value)}  [95 %: ${e3(r.fit.sigma_l_pa.ci_low)} – ${e3(r.fit.sigma_l_pa.ci_high)}]`]);
    if (r.fit.exponent) rows.push(['a', `${r.fit.exponent.value.toFixed(3)}  [95 %: ${r.fit.exponent.ci_low.toFixed(3)} – ${r.fit.exponent.ci_high.toFixed(3)}]`]);
  } else if (r.fit_note) {
    rows.push(['fit', r.fit_note]);
  }
  for (const h of r.history) {
    rows.push([`offset ${h.curve} − ${h.reference}`, `ΔE = ${h.offset.toFixed(4)} ± ${h.offset_se.toFixed(4)}, constant above ${h.constant_above_pa == null ? '—' : `${(h.constant_above_pa / 1e3).toFixed(1)} kPa`}`]);
  }
  const tb = $('#anasummary tbody');
  tb.innerHTML = '';
  for (const [k, v] of rows) {
    const tr = document.createElement('tr');
    tr.innerHTML = '<th></th><td></td>';
    tr.children[0].textContent = k;
    tr.children[1].textContent = v;
    tb.appendChild(tr);
  }
  say($('#ananote'), analysisDone(r));
  return r;
}

function analysisDone(r) {
  return `${r.curves.length} run(s) analysed: ${r.curves.map((c) => `${c.label} ${c.samples} loading samples`).join(', ')}.`;
}

// The daemon answers 201 to a queued run a moment before its rig summary lists it; a run
// posted in that gap is checked against the box as it was (and refused again). So: wait
// until the summary shows the run queued, running, or done filling the box.
async function untilQueued(id, ms = 3000) {
  const t0 = Date.now();
  while (Date.now() - t0 < ms) {
    const rig = await api('GET', '/api/v1/rig');
    const listed = (rig.run && rig.run.id === id) || (rig.queue || []).includes(id) || (rig.specimen && rig.specimen.filled_by_run === id);
    if (listed) return;
    await new Promise((r) => setTimeout(r, 100));
  }
}

// Save the editor's protocol under a name (the daemon checks it first, like a run).
async function saveProtocol() {
  const name = $('#savename').value.trim();
  if (!/^[A-Za-z0-9_-]{1,64}$/.test(name)) throw new Refusal(name ? `"${name}" cannot be a protocol name: use 1–64 letters, digits, _ or -.` : 'Give the protocol a name first (letters, digits, _ or -).');
  return api('POST', `/api/v1/protocols?name=${encodeURIComponent(name)}`, protocolBody());
}

// Soft-delete the run on view (the store keeps it, marked deleted, for the audit).
async function deleteRun() {
  const id = S.selectedRun;
  if (id == null) throw new Refusal('Open a run first.');
  if (!window.confirm(`Delete run ${id}? It disappears from the list (the store keeps it, marked deleted).`)) throw new Refusal('Not deleted.');
  return api('DELETE', `/api/v1/runs/${id}?reason=${encodeURIComponent('deleted from the dashboard')}`);
}

// POST /rig/specimen: the protocol in the editor names the specimen and its preparation;
// with none loaded, the daemon fills the specimen of the last run again.
async function newSpecimen() {
  const text = $('#protojson').value.trim();
  return api('POST', '/api/v1/rig/specimen', text ? protocolBody() : undefined);
}

// ---------- Wiring ----------
// A button that POSTs (or otherwise asks) and says what came back beside itself.
function onClick(sel, request, opts) {
  const btn = $(sel);
  btn.addEventListener('click', () => act(btn, request, opts));
}

// Pause, resume, abort: the active run, as of the last poll.
function runCtl(action) {
  return async () => {
    const run = S.lastRun;
    if (!run) throw new Refusal('There is no active run.');
    await api('POST', `/api/v1/runs/${run.id}/${action}`);
    return run;
  };
}

function dryRunText(r) {
  return `dry run: ${r.final_state}${r.fault ? ` (${r.fault})` : ''}\npredicted duration ${r.duration_s.toFixed(1)} s\npeak σx ${(r.peak_stress_pa[0] / 1e3).toFixed(2)} kPa, σy ${(r.peak_stress_pa[1] / 1e3).toFixed(2)} kPa\nvoid ratio ${r.initial_void_ratio.toFixed(4)} → ${r.final_void_ratio.toFixed(4)}\nlimit hits: ${r.limit_hits.length ? r.limit_hits.map((h) => `${h[0].toFixed(1)} s: ${h[1]}`).join('; ') : 'none'}`;
}

function wireControl() {
  onClick('#reset', () => api('POST', '/api/v1/rig/reset'), { busy: 'resetting…', done: () => 'Reset: the rig is armed.' });
  onClick('#validate', () => api('POST', '/api/v1/protocols/validate', protocolBody()), { busy: 'checking…', done: (r) => `valid: "${r.name}", ${r.expanded_steps} steps: ${r.labels.join(' → ')}` });
  onClick('#dryrun', () => api('POST', '/api/v1/protocols/dry-run', protocolBody()), { busy: 'running dry run…', done: dryRunText });
  onClick('#start', () => api('POST', '/api/v1/runs', protocolBody()), { busy: 'starting…', done: (r) => `run ${r.id} created (queue position ${r.queue_position})` });
  onClick('#save', saveProtocol, { busy: 'saving…', done: (r) => `saved as "${r.name}"`, after: () => loadProtocols(true) });
  for (const id of ['#newspec', '#newspec-live']) onClick(id, newSpecimen, { busy: 'queueing a new specimen…', done: (r) => `"New specimen" run ${r.id} queued first (${r.state}).` });
  onClick('#take', takeControl, { busy: 'taking control…', done: (r) => `control: ${r.control.holder}` });
  onClick('#release', () => api('DELETE', '/api/v1/rig/control'), { done: () => 'released' });
  onClick('#tare', () => api('POST', '/api/v1/rig/tare'), { busy: 'taring…', done: (r) => `tared ${r.tared.length} load cells` });
  onClick('#pause', runCtl('pause'), { done: (r) => `pause requested for run ${r.id}` });
  onClick('#resume', runCtl('resume'), { done: (r) => `resume requested for run ${r.id}` });
  onClick('#resume-live', runCtl('resume'), { done: (r) => `resume requested for run ${r.id}` });
  onClick('#abort', runCtl('abort'), { done: (r) => `abort requested for run ${r.id}` });
  onClick('#jog', () => api('POST', '/api/v1/rig/jog', { plate: $('#jogplate').value, velocity_m_per_s: Number($('#jogv').value) / 1e3, duration_s: Number($('#jogt').value) }), { done: () => 'jogging' });
}

function wireRuns() {
  $('#refresh').addEventListener('click', refreshRuns);
  for (const id of ['#fstate', '#ftag', '#fspec']) $(id).addEventListener('change', refreshRuns);
  onClick('#compare', compare, { busy: 'comparing…', done: (r) => r });
  onClick('#analyse', analyse, { busy: 'analysing…', done: analysisDone });
  onClick('#delete', deleteRun, { busy: 'deleting…', done: (r) => `run ${r.id} deleted`, after: () => { $('#rundetail').hidden = true; refreshRuns(); } });
  $('#align').addEventListener('change', () => { if (!$('#comparebox').hidden) $('#compare').click(); });
  onClick('#dlcsv', () => download('csv'), { busy: 'preparing the CSV…', done: (name) => `downloaded ${name}` });
  onClick('#dljson', () => download('json'), { busy: 'preparing the JSON…', done: (name) => `downloaded ${name}` });
}

function wire() {
  $('#loginform').addEventListener('submit', (ev) => { ev.preventDefault(); login($('#token').value.trim()); });
  $('#estop').addEventListener('click', estop);
  for (const tab of $$('.tab')) {
    tab.addEventListener('click', () => {
      $$('.tab').forEach((t) => t.classList.toggle('active', t === tab));
      $$('.view').forEach((v) => { v.hidden = v.id !== `view-${tab.dataset.view}`; });
      if (tab.dataset.view === 'runs') refreshRuns();
    });
  }
  $('#rate').addEventListener('change', () => { S.rate = Number($('#rate').value); connect(); });
  $('#freeze').addEventListener('click', () => {
    S.frozen = !S.frozen;
    $('#freeze').setAttribute('aria-pressed', String(S.frozen));
    $('#freeze').textContent = S.frozen ? 'Resume charts' : 'Pause charts';
  });
  for (const box of $$('.showall')) {
    box.addEventListener('change', () => {
      S.showAll = box.checked;
      for (const other of $$('.showall')) other.checked = S.showAll;
      rebuildPhaseCharts();
    });
  }
  $('#protojson').addEventListener('change', () => { try { showProtocol(JSON.parse($('#protojson').value)); } catch { /* keep the text */ } });
  wireControl();
  wireRuns();
}

// A handle for the browser tests (and the curious operator's console).
window.biax = { state: S };

wire();
const fromUrl = new URLSearchParams(location.search).get('token');
if (fromUrl) {
  history.replaceState(null, '', location.pathname);
  login(fromUrl);
} else if (S.token) {
  login(S.token);
} else {
  $('#login').hidden = false;
}
