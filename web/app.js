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
  live: { t: [], sx: [], sy: [], sz: [], p: [[], [], [], []], e: [], sxe: [] },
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
  es.addEventListener('alarm', (m) => showAlarm(`ALARM: ${JSON.parse(m.data).data.message}`));
  es.addEventListener('dropped', (m) => { $('#conn').textContent = `live (${JSON.parse(m.data).dropped} dropped)`; });
}

function push(arr, v) {
  arr.push(v);
  if (arr.length > MAX_POINTS) arr.shift();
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
    push(L.sxe, d.stress_x_pa / 1e3);
    push(L.e, d.void_ratio);
  }
  $('#sx').textContent = (d.stress_x_pa / 1e3).toFixed(2);
  $('#sy').textContent = (d.stress_y_pa / 1e3).toFixed(2);
  $('#sz').textContent = (d.stress_z_pa / 1e3).toFixed(2);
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
    if (['done', 'aborted', 'faulted'].includes(data.state)) refreshRuns();
  }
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

function chartOpts(el, title, series, xlog = false, points = false) {
  const width = Math.max(300, el.clientWidth || 420);
  return {
    width,
    height: 240,
    title: '',
    plugins: [wheelPanPlugin()],
    scales: { x: xlog ? { time: false, distr: 3, log: 10 } : { time: false } },
    axes: [{ label: title[0] }, { label: title[1] }],
    series: [{}, ...series.map((name, i) => ({
      label: name,
      stroke: COLOURS[i % COLOURS.length],
      width: 2,
      ...(points ? { paths: () => null, points: { show: true, size: 4, fill: COLOURS[i % COLOURS.length] } } : {}),
    }))],
  };
}

function initCharts() {
  const mk = (id, title, series, xlog, points) => {
    const el = document.getElementById(id);
    el.innerHTML = '';
    const data = [[], ...series.map(() => [])];
    return new uPlot(chartOpts(el, title, series, xlog, points), data, el);
  };
  S.charts.stress = mk('c-stress', ['t (s)', 'kPa'], ['σx', 'σy', 'σz']);
  S.charts.pos = mk('c-pos', ['t (s)', 'mm'], PLATES);
  S.charts.evs = mk('c-evs', ['σx (kPa)', 'E'], ['E'], true, true);
  window.addEventListener('resize', () => {
    for (const [k, c] of Object.entries(S.charts)) {
      const el = c.root.parentElement;
      if (el && el.clientWidth) c.setSize({ width: el.clientWidth, height: 240 });
      if (k === 'run' || k === 'cmp') continue;
    }
  });
}

function sortedPairs(xs, ys) {
  const idx = xs.map((_, i) => i).sort((a, b) => xs[a] - xs[b]);
  return [idx.map((i) => xs[i]), idx.map((i) => ys[i])];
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
  set(S.charts.evs, sortedPairs(L.sxe, L.e));
}

// ---------- Polling the rig summary (supervisor, control holder, run) ----------
async function poll() {
  try {
    const rig = await api('GET', '/api/v1/rig');
    S.rig = rig;
    const sup = rig.supervisor.state;
    const el = $('#supervisor');
    el.textContent = sup === 'armed' ? 'supervisor armed' : sup === 'tripped' ? `TRIPPED: ${rig.supervisor.reason}` : sup === 'not_ready' ? `NOT READY: ${rig.supervisor.reason}` : 'E-STOPPED';
    el.className = sup === 'armed' ? 'pill ok' : 'pill bad';
    if (sup === 'armed') $('#alarm').hidden = true;
    $('#holder').textContent = rig.control ? `${rig.control.holder} (${rig.control.expires_in_s} s left)` : 'nobody';
    const run = rig.run;
    $('#runstate').textContent = run ? `run ${run.id}: ${run.state}` : (rig.queue_waiting ? `${rig.queue.length} queued, waiting` : rig.queue.length ? `${rig.queue.length} queued` : 'no run');
    $('#runstate').title = rig.queue_waiting || '';
    $('#runstate').className = run ? 'pill ok' : rig.queue_waiting ? 'pill bad' : 'pill';
    $('#activerun').textContent = run ? `run ${run.id} — ${run.state}, step ${run.step ?? '—'} ${run.step_label ?? ''}, ${run.samples_recorded} samples` : 'none';
    $('#step').textContent = run && run.step_label ? run.step_label : '—';
    S.lastRun = run;
    renderLinks(rig.links || []);
  } catch (e) {
    $('#supervisor').textContent = `daemon: ${e.message}`;
    $('#supervisor').className = 'pill bad';
  }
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

async function loadProtocols() {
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
  showProtocol(structuredClone(list.items[0].protocol));
}

function currentProtocol() {
  try {
    return JSON.parse($('#protojson').value);
  } catch (e) {
    throw new Error(`the protocol JSON does not parse: ${e.message}`);
  }
}

async function protoAction(path, describe) {
  const out = $('#protoresult');
  try {
    const r = await api('POST', path, currentProtocol());
    say(out, describe(r));
  } catch (e) {
    say(out, e.field ? `${e.message}\n(field: ${e.field})` : e.message, true);
  }
}

// ---------- Runs ----------
async function refreshRuns() {
  const q = new URLSearchParams();
  if ($('#fstate').value) q.set('state', $('#fstate').value);
  if ($('#ftag').value) q.set('tag', $('#ftag').value);
  if ($('#fspec').value) q.set('specimen', $('#fspec').value);
  q.set('limit', '100');
  try {
    const page = await api('GET', `/api/v1/runs?${q}`);
    const tb = $('#runtable tbody');
    tb.innerHTML = '';
    for (const r of page.items) {
      const tr = document.createElement('tr');
      tr.dataset.id = r.id;
      tr.innerHTML = `<td><input type="checkbox" aria-label="select run ${r.id}" data-id="${r.id}"></td><td>${r.id}</td><td></td><td>${r.state}</td><td></td><td>${r.sample_count}</td><td>${(r.created_at || '').replace('T', ' ').slice(0, 19)}</td>`;
      tr.children[2].textContent = r.name;
      tr.children[4].textContent = r.specimen_powder || '';
      tr.addEventListener('click', (ev) => { if (ev.target.tagName !== 'INPUT') showRun(r.id); });
      tb.appendChild(tr);
    }
  } catch (e) {
    $('#runtable tbody').innerHTML = `<tr><td colspan="7" class="err"></td></tr>`;
    $('#runtable tbody td').textContent = e.message;
  }
}

async function runCurve(id) {
  const rec = await api('GET', `/api/v1/runs/${id}`);
  const every = Math.max(1, Math.ceil(rec.sample_count / 2000));
  const data = await api('GET', `/api/v1/runs/${id}/samples?format=json&every=${every}`);
  const xs = [];
  const ys = [];
  for (const s of data.samples) {
    const d = s.derived;
    if (d.void_ratio != null && d.stress_x_pa > 1) { xs.push(d.stress_x_pa / 1e3); ys.push(d.void_ratio); }
  }
  return { rec, xs, ys, events: data.events || [] };
}

async function showRun(id) {
  const box = $('#rundetail');
  box.hidden = false;
  S.selectedRun = id;
  const { rec, xs, ys } = await runCurve(id);
  $('#rdtitle').textContent = `Run ${id}: ${rec.start.name} — ${rec.state}${rec.stop ? ` (${rec.stop.reason})` : ''}`;
  $('#rdspec').textContent = JSON.stringify({ specimen: rec.start.specimen, operator: rec.start.operator, backend: rec.start.backend, calibrations: rec.start.calibration_ids, protocol: rec.start.protocol }, null, 2);
  const ev = await api('GET', `/api/v1/runs/${id}/events`);
  const ol = $('#rdevents');
  ol.innerHTML = '';
  for (const e of ev.events) {
    const li = document.createElement('li');
    li.textContent = `${e.time_s.toFixed(2)} s ${e.kind}: ${e.message}`;
    ol.appendChild(li);
  }
  const el = $('#c-run');
  el.innerHTML = '';
  S.charts.run = new uPlot(chartOpts(el, ['σx (kPa)', 'E'], [`run ${id}`], true, true), sortedPairs(xs, ys), el);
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
}

// Overlay E(σx) of several runs; optionally shift each curve in E so that all agree at the
// highest stress they have in common (the paper: preparation history shifts E by an offset).
async function compare() {
  const ids = $$('#runtable input[type=checkbox]:checked').map((c) => Number(c.dataset.id));
  const note = $('#cmpnote');
  $('#comparebox').hidden = false;
  if (ids.length < 2) { say(note, 'Select at least two runs.', true); return; }
  const curves = await Promise.all(ids.map(runCurve));
  const common = Math.min(...curves.map((c) => Math.max(...c.xs)));
  const eAt = (c, x) => {
    let best = null;
    c.xs.forEach((v, i) => { if (best === null || Math.abs(Math.log(v / x)) < Math.abs(Math.log(c.xs[best] / x))) best = i; });
    return best === null ? 0 : c.ys[best];
  };
  const align = $('#align').checked;
  const ref = eAt(curves[0], common);
  const shifted = curves.map((c) => {
    const off = align ? ref - eAt(c, common) : 0;
    return { ...c, off, ys: c.ys.map((y) => y + off) };
  });
  // One x axis for all: the union of stresses; each series has values only at its own points.
  const all = [...new Set(shifted.flatMap((c) => c.xs))].sort((a, b) => a - b);
  const index = new Map(all.map((x, i) => [x, i]));
  const series = shifted.map((c) => {
    const ys = new Array(all.length).fill(null);
    c.xs.forEach((x, i) => { ys[index.get(x)] = c.ys[i]; });
    return ys;
  });
  const el = $('#c-cmp');
  el.innerHTML = '';
  S.charts.cmp = new uPlot(chartOpts(el, ['σx (kPa)', 'E'], shifted.map((c) => `run ${c.rec.id}: ${c.rec.start.name}`), true, true), [all, ...series], el);
  say(note, align ? `E offsets aligned at σx = ${common.toFixed(1)} kPa: ${shifted.map((c) => `run ${c.rec.id} ${c.off >= 0 ? '+' : ''}${c.off.toFixed(4)}`).join(', ')}` : `${ids.length} runs, no alignment.`);
}

// The paper's evaluation of the selected runs (GET /api/v1/analysis): the r-rescaled
// derivatives on one log–log chart with the fitted relation, and the numbers beside it.
async function analyse() {
  const ids = $$('#runtable input[type=checkbox]:checked').map((c) => Number(c.dataset.id));
  const box = $('#analysisbox');
  const note = $('#ananote');
  box.hidden = false;
  if (ids.length < 1) { say(note, 'Select at least one run (two or more for a collapse score).', true); return; }
  const q = new URLSearchParams({ runs: ids.join(','), family: $('#afamily').value, bandwidth_decades: $('#abandwidth').value || '0.2' });
  const minKpa = Number($('#aminstress').value);
  if (minKpa > 0) q.set('min_stress_pa', String(minKpa * 1e3));
  let r;
  try {
    r = await api('GET', `/api/v1/analysis?${q}`);
  } catch (e) {
    say(note, e.message, true);
    return;
  }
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
  const opts = chartOpts(el, ['σx (kPa)', 'r·(−dE/dσ) (m/Pa)'], names, true, false);
  opts.scales.y = { distr: 3, log: 10 };
  opts.series.forEach((s) => { if (s.label) s.spanGaps = true; });
  // m/Pa values are ~1e-11: label the log axis in exponent form, draw the fit dashed.
  opts.axes[1].values = (u, vals) => vals.map((v) => (v == null ? '' : v.toExponential(0)));
  opts.axes[1].size = 70;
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
  say(note, `${r.curves.length} run(s) analysed: ${r.curves.map((c) => `${c.label} ${c.samples} loading samples`).join(', ')}.`);
}

// ---------- Wiring ----------
function ctl(path, body, describe = () => 'ok') {
  return async () => {
    const out = $('#ctlresult');
    try {
      const r = await api('POST', path, body === undefined ? undefined : body());
      say(out, describe(r));
      poll();
    } catch (e) {
      say(out, e.message, true);
    }
  };
}

function runCtl(action) {
  return async () => {
    const run = S.lastRun;
    if (!run) { say($('#ctlresult'), 'no active run', true); return; }
    await ctl(`/api/v1/runs/${run.id}/${action}`, undefined, () => `${action} requested for run ${run.id}`)();
  };
}

function wire() {
  $('#loginform').addEventListener('submit', (ev) => { ev.preventDefault(); login($('#token').value.trim()); });
  $('#estop').addEventListener('click', estop);
  $('#reset').addEventListener('click', ctl('/api/v1/rig/reset', undefined, () => 'reset'));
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
  $('#protojson').addEventListener('change', () => { try { showProtocol(JSON.parse($('#protojson').value)); } catch { /* keep the text */ } });
  $('#validate').addEventListener('click', () => protoAction('/api/v1/protocols/validate', (r) => `valid: "${r.name}", ${r.expanded_steps} steps: ${r.labels.join(' → ')}`));
  $('#dryrun').addEventListener('click', () => protoAction('/api/v1/protocols/dry-run', (r) =>
    `dry run: ${r.final_state}${r.fault ? ` (${r.fault})` : ''}\npredicted duration ${r.duration_s.toFixed(1)} s\npeak σx ${(r.peak_stress_pa[0] / 1e3).toFixed(2)} kPa, σy ${(r.peak_stress_pa[1] / 1e3).toFixed(2)} kPa\nvoid ratio ${r.initial_void_ratio.toFixed(4)} → ${r.final_void_ratio.toFixed(4)}\nlimit hits: ${r.limit_hits.length ? r.limit_hits.map((h) => `${h[0].toFixed(1)} s: ${h[1]}`).join('; ') : 'none'}`));
  $('#start').addEventListener('click', () => protoAction('/api/v1/runs', (r) => `run ${r.id} created (queue position ${r.queue_position})`));
  $('#take').addEventListener('click', ctl('/api/v1/rig/control', () => ({ ttl_s: 3600 }), (r) => `control: ${r.control.holder}`));
  $('#release').addEventListener('click', async () => { try { await api('DELETE', '/api/v1/rig/control'); say($('#ctlresult'), 'released'); } catch (e) { say($('#ctlresult'), e.message, true); } });
  $('#tare').addEventListener('click', ctl('/api/v1/rig/tare', undefined, (r) => `tared ${r.tared.length} load cells`));
  $('#pause').addEventListener('click', runCtl('pause'));
  $('#resume').addEventListener('click', runCtl('resume'));
  $('#abort').addEventListener('click', runCtl('abort'));
  $('#jog').addEventListener('click', ctl('/api/v1/rig/jog', () => ({ plate: $('#jogplate').value, velocity_m_per_s: Number($('#jogv').value) / 1e3, duration_s: Number($('#jogt').value) }), () => 'jogging'));
  $('#refresh').addEventListener('click', refreshRuns);
  for (const id of ['#fstate', '#ftag', '#fspec']) $(id).addEventListener('change', refreshRuns);
  $('#compare').addEventListener('click', compare);
  $('#analyse').addEventListener('click', analyse);
  $('#align').addEventListener('change', () => { if (!$('#comparebox').hidden) compare(); });
  $('#dlcsv').addEventListener('click', () => download('csv'));
  $('#dljson').addEventListener('click', () => download('json'));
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
