// The dashboard: one page the gateway serves itself (no install, no outside request). Live
// state from the SSE stream `/v1/telemetry`; commands through the same HTTP API as any
// client; teleop over `/v1/teleop`. With `http.token` set it asks for the token once and
// keeps it for this tab only (sessionStorage). `window.ugv` is a read-only hook for tests.

import { createMap } from './map.js';
import { createPlots } from './plots.js';
import { createJoystick } from './joystick.js';

// State events per second (`?rate_hz=` in the page's address changes it).
const TELEMETRY_HZ = Number(new URLSearchParams(location.search).get('rate_hz')) || 20;
const $ = (id) => document.getElementById(id);

let token = sessionStorage.getItem('ugv-token');
let tokenNeeded = false;
let latest = null;
let received = 0;
let handlingMs = 0;
let teleopLimits = { max_speed_mps: 0.5, max_angular_rate_radps: 1.0, deadline_s: 0.5 };
let maxTorque = null;
let activeId = 0;
let duration = null;
const queuedPlans = [];

function headers(json) {
  const h = { 'X-UGV-Client': 'dashboard' };
  if (json) h['Content-Type'] = 'application/json';
  if (token) h.Authorization = `Bearer ${token}`;
  return h;
}

async function api(method, path, body) {
  const r = await fetch(path, { method, headers: headers(body !== undefined), body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await r.json().catch(() => null);
  if (r.status === 401) askToken(data?.detail || 'the gateway refused the token');
  return { ok: r.ok, status: r.status, data };
}

function say(label, r) {
  const el = $('answer');
  const words = r.ok ? (r.data?.mode ? `now ${r.data.mode}` : 'done') : `${r.status}: ${r.data?.detail || 'no answer'}`;
  el.textContent = `${label} — ${words}`;
  el.className = r.ok ? '' : 'refused';
}

// ---- token -------------------------------------------------------------------------------

function askToken(why) {
  const dialog = $('token-dialog');
  $('token-error').textContent = why || '';
  if (!dialog.open) dialog.showModal();
}

$('token-dialog').addEventListener('close', async () => {
  const given = $('token-input').value.trim();
  $('token-input').value = '';
  if (!given) return askToken('a token is needed to command this rover');
  token = given;
  // A change of nothing: checks the token without touching the rover.
  const r = await api('PATCH', '/v1/params', {});
  if (r.status === 401) { token = null; return; }
  sessionStorage.setItem('ugv-token', token);
  $('token-error').textContent = '';
  joystick.reconnect();
  loadParams();
});

// ---- status and plots --------------------------------------------------------------------

const map = createMap($('map'), () => {});
const plots = createPlots($('plots'), [
  { title: 'tracking errors xe, ye (m), θe (rad)', series: [
    { label: 'xe', get: s => s.xe_m }, { label: 'ye', get: s => s.ye_m }, { label: 'θe', get: s => s.thetae_rad }] },
  { title: 'velocity errors ve (m/s), ωe (rad/s)', series: [
    { label: 've', get: s => s.ve_mps }, { label: 'ωe', get: s => s.omegae_radps }] },
  { title: 'wheel torques (N·m) and their limit', series: [
    { label: 'right', get: s => s.torque_nm[0] }, { label: 'left', get: s => s.torque_nm[1] }],
    limits: () => (maxTorque ? [maxTorque, -maxTorque] : []) },
  { title: 'lumped estimates τ̂d1, τ̂d2 (N·m)', series: [
    { label: 'τ̂d1', get: s => s.estimate_nm[0] }, { label: 'τ̂d2', get: s => s.estimate_nm[1] }] },
  // Law wheel-friction only: empty with the paper's laws.
  { title: 'wheel friction estimates: Coulomb (N·m)', series: [
    { label: 'right', get: s => (s.wheel_friction ? s.wheel_friction.coulomb_nm[0] : NaN) },
    { label: 'left', get: s => (s.wheel_friction ? s.wheel_friction.coulomb_nm[1] : NaN) }] },
]);

// A wheel's friction as its estimates say: Coulomb plus viscous per rad/s.
const wheelFriction = (f, k) =>
  `${f.coulomb_nm[k].toFixed(2)} N·m + ${f.viscous_nm_s_per_rad[k].toFixed(3)} N·m·s/rad`;

function showState(s) {
  map.setRover({ x: s.x_m, y: s.y_m, theta: s.theta_rad });
  if (!latest) map.fit(); // the first state: the rover in view
  latest = s;
  received += 1;
  map.setReference(s.trajectory_id ? { x: s.xr_m, y: s.yr_m } : null);
  plots.push(s.t_s, s);
  const mode = $('mode');
  mode.textContent = s.arm_pending ? `${s.mode} (vehicle confirming)` : s.mode;
  mode.className = `chip ${s.mode}`;
  $('link').textContent = `link: ${s.link.malformed} malformed, ${s.link.bad_values} bad, ${s.link.dropped_commands} dropped`;
  $('backend').textContent = `back end: ${s.backend}${s.vehicle_mode === null ? '' : `, autopilot mode ${s.vehicle_mode}`}`;
  $('fault').textContent = s.latched ? `latched: ${s.latched.reason}${s.latched.fault ? ` (${s.latched.fault})` : ''}` : '';
  if (s.trajectory_id !== activeId) trajectoryChanged(s.trajectory_id);
  const rows = [
    ['trajectory', s.trajectory_id ? `#${s.trajectory_id}` : 'none'],
    ['elapsed', s.trajectory_id ? `${s.trajectory_elapsed_s.toFixed(1)}${duration ? ` / ${duration.toFixed(1)}` : ''} s` : '—'],
    ['waypoint', s.trajectory_id ? String(s.waypoint_index) : '—'],
    ['queued', String(s.queued)],
    ['speed', `${s.v_mps.toFixed(2)} m/s, ${s.omega_radps.toFixed(2)} rad/s`],
    ['tick', `${(s.period_s * 1e3).toFixed(2)} ms, jitter ≤ ${(s.max_jitter_s * 1e3).toFixed(2)} ms`],
    ['overruns', `${s.overruns} of ${s.ticks}`],
    ['compute', `${(s.compute_s * 1e6).toFixed(0)} µs`],
  ];
  if (s.wheel_friction) {
    rows.push(['friction, right', wheelFriction(s.wheel_friction, 0)],
      ['friction, left', wheelFriction(s.wheel_friction, 1)]);
  }
  $('progress').replaceChildren(...rows.flatMap(([k, v]) => {
    const dt = document.createElement('dt'); dt.textContent = k;
    const dd = document.createElement('dd'); dd.textContent = v;
    return [dt, dd];
  }));
}

async function trajectoryChanged(id) {
  activeId = id;
  duration = null;
  if (!id) { map.setPlan(null); return; }
  const r = await api('GET', `/v1/trajectories/${id}/path`);
  if (r.ok) {
    map.setPlan(r.data);
    duration = r.data.duration_s;
    const k = queuedPlans.findIndex(q => q.id === id);
    if (k >= 0) queuedPlans.splice(0, k + 1);
    map.setQueued(queuedPlans);
  }
}

function connectTelemetry() {
  const es = new EventSource(`/v1/telemetry?rate_hz=${TELEMETRY_HZ}`);
  es.addEventListener('state', (e) => {
    const t0 = performance.now();
    showState(JSON.parse(e.data));
    handlingMs += performance.now() - t0;
  });
  es.onerror = () => { $('mode').textContent = 'no telemetry'; };
}

// ---- commands ----------------------------------------------------------------------------

const command = (label, path) => async () => say(label, await api('POST', path));
$('arm').onclick = command('Arm', '/v1/arm');
$('disarm').onclick = command('Disarm', '/v1/disarm');
$('reset').onclick = command('Reset', '/v1/reset');
$('estop').onclick = command('E-stop', '/v1/estop');
$('stop').onclick = async () => say('Stop', await api('DELETE', '/v1/trajectories/current'));
$('identify').onclick = async () => {
  $('answer').textContent = 'Identify — driving the manoeuvre (about 30 s)…';
  $('answer').className = '';
  const r = await api('POST', '/v1/identify', { room_m: Number($('identify-room').value) });
  say('Identify', r);
  if (r.ok) $('identified').textContent = r.data.vehicle_toml;
};
window.addEventListener('keydown', (e) => {
  if (e.code === 'Space' && !e.target.closest('input, textarea, dialog')) {
    e.preventDefault();
    $('estop').click();
  }
});

function request() {
  const n = (id) => Number($(id).value);
  return {
    kind: 'waypoints',
    points: map.points.map(p => ({ x_m: p.x, y_m: p.y })),
    limits: { max_speed_mps: n('max-speed'), max_accel_mps2: n('max-accel'), max_angular_rate_radps: 1.5,
      max_lateral_accel_mps2: 0.5, min_turn_radius_m: 0.1 },
    stop_at_end: true,
    start_from_current_pose: true,
  };
}

let fileRequest = null;
const body = () => fileRequest || request();

$('preview').onclick = async () => {
  const r = await api('POST', '/v1/trajectories?dry_run=true', body());
  say('Preview', r.ok ? { ok: true, data: {} } : r);
  if (r.ok) {
    map.setPreview(r.data);
    $('answer').textContent = `Preview — ${r.data.length_m.toFixed(2)} m in ${r.data.duration_s.toFixed(1)} s`;
  }
};
const submit = (queue) => async () => {
  const r = await api('POST', `/v1/trajectories${queue ? '?mode=queue' : ''}`, body());
  say(queue ? 'Queue' : 'Send', r.ok ? { ok: true, data: {} } : r);
  if (!r.ok) return;
  $('answer').textContent = `${queue ? 'Queued' : 'Sent'} #${r.data.id}: ${r.data.length_m.toFixed(2)} m, ${r.data.duration_s.toFixed(1)} s`;
  if (queue) {
    const path = await api('GET', `/v1/trajectories/${r.data.id}/path`);
    if (path.ok) { queuedPlans.push({ id: r.data.id, ...path.data }); map.setQueued(queuedPlans); }
  }
  fileRequest = null;
  map.clearPoints();
};
$('send').onclick = submit(false);
$('queue').onclick = submit(true);
$('clear-points').onclick = () => { fileRequest = null; map.clearPoints(); };
$('fit').onclick = () => map.fit();
$('load').onchange = async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    fileRequest = JSON.parse(await file.text());
    $('answer').textContent = `Loaded ${file.name}: Preview, Send or Queue it`;
    $('answer').className = '';
  } catch (err) {
    $('answer').textContent = `${file.name} is not JSON: ${err.message}`;
    $('answer').className = 'refused';
  }
  e.target.value = '';
};

// ---- parameters --------------------------------------------------------------------------

async function loadParams() {
  const r = await api('GET', '/v1/params');
  if (!r.ok) return;
  const form = $('params');
  form.replaceChildren();
  for (const p of r.data.params) {
    if (p.name === 'MAX_TORQUE') maxTorque = p.value;
    if (p.name === 'TELEOP_SPEED') teleopLimits.max_speed_mps = p.value;
    if (p.name === 'TELEOP_YAW_RATE') teleopLimits.max_angular_rate_radps = p.value;
    if (p.name === 'TELEOP_DEADLINE') teleopLimits.deadline_s = p.value;
    const label = document.createElement('label');
    label.textContent = `${p.name} (${p.unit})`;
    label.title = `${p.description}; ${p.range}; ${p.live === 'tunable' ? 'live, ×2 per step' : 'only while disarmed'}`;
    const input = document.createElement('input');
    input.type = 'number'; input.step = 'any'; input.value = p.value; input.name = p.name;
    input.onchange = async () => {
      const answer = await api('PATCH', '/v1/params', { [p.name]: Number(input.value) });
      say(`${p.name} = ${input.value}`, answer.ok ? { ok: true, data: {} } : answer);
      if (!answer.ok) input.value = p.value; else loadParams();
    };
    form.append(label, input);
  }
  $('teleop-limits').textContent = `teleop: |v| ≤ ${teleopLimits.max_speed_mps} m/s, |ω| ≤ ${teleopLimits.max_angular_rate_radps} rad/s; stops ${teleopLimits.deadline_s} s after the last setpoint`;
}

// ---- teleop ------------------------------------------------------------------------------

const joystick = createJoystick($('joystick'), () => {
  const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
  // The token as a subprotocol (hex of its UTF-8), never in the URL that proxies log.
  const hex = (text) => [...new TextEncoder().encode(text)].map(b => b.toString(16).padStart(2, '0')).join('');
  const protocols = token ? ['ugv.teleop.v1', `ugv.bearer.${hex(token)}`] : ['ugv.teleop.v1'];
  const ws = new WebSocket(`${scheme}://${location.host}/v1/teleop`, protocols);
  ws.onmessage = (e) => {
    const error = JSON.parse(e.data);
    $('answer').textContent = `Teleop — ${error.detail}`;
    $('answer').className = 'refused';
  };
  return ws;
}, () => teleopLimits);

// ---- start -------------------------------------------------------------------------------

window.ugv = Object.freeze({
  state: () => ({
    rover: map.rover && { ...map.rover },
    trail: map.trail.length,
    trailEnd: map.trail.length ? [...map.trail[map.trail.length - 1]] : null,
    points: map.points.map(p => ({ ...p })),
    preview: map.preview ? map.preview.points.length : 0,
    plan: map.plan ? map.plan.points.length : 0,
    seq: latest?.seq ?? null,
    mode: latest?.mode ?? null,
    received,
    // Main-thread time spent on telemetry: handling each message, and drawing.
    busyMs: handlingMs + map.drawMs + plots.drawMs(),
    teleopSent: joystick.state.sent,
    tokenNeeded,
    toScreen: (x, y) => map.toScreen(x, y),
  }),
});

async function start() {
  const doc = await fetch('/openapi.json').then(r => r.json()).catch(() => null);
  tokenNeeded = Boolean(doc?.components?.securitySchemes?.bearer);
  if (tokenNeeded && !token) askToken();
  connectTelemetry();
  loadParams();
}
start();
