// The dashboard in a real browser: Debian's Chromium, driven by playwright-core (no browser
// download), against a gateway on its embedded simulator. Each scenario prints what it saw;
// the last line is a JSON summary that gateway/tests/dashboard.rs checks.
//
// usage: node dashboard.mjs --url http://127.0.0.1:PORT --scenario drive|token|bench
//        [--token T] [--screenshot FILE] [--cert FILE]
// With --cert (the server's PEM certificate, for an https:// URL) Chromium trusts that one
// key by its SPKI hash, as an operator's browser would after pinning a field certificate;
// node's own fetch trusts the CA in NODE_EXTRA_CA_CERTS.
// The bench scenario prints the page's frame rate and main-thread time per telemetry message
// at 50 and 200 state events a second, once the plots hold a full 30 s window.

import { createHash, X509Certificate } from 'node:crypto';
import { readFileSync } from 'node:fs';
import { chromium } from 'playwright-core';

const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith('--')) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
const url = args.url;
const sleep = (ms) => new Promise(r => setTimeout(r, ms));

async function state() {
  return (await fetch(`${url}/v1/state`)).json();
}

async function until(what, timeoutMs, check) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await check();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(50);
  }
}

/// Chromium's flag that trusts the certificate in `file` by its public key's SHA-256.
function trustCertificate(file) {
  const spki = new X509Certificate(readFileSync(file)).publicKey.export({ type: 'spki', format: 'der' });
  return `--ignore-certificate-errors-spki-list=${createHash('sha256').update(spki).digest('base64')}`;
}

async function open(path = '/') {
  const browser = await chromium.launch({
    executablePath: process.env.UGV_CHROMIUM || '/usr/bin/chromium',
    args: ['--no-sandbox', '--disable-gpu', ...(args.cert ? [trustCertificate(args.cert)] : [])],
  });
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  const errors = [], foreign = [];
  const origin = new URL(url).origin;
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('request', (r) => {
    const u = r.url();
    if (!u.startsWith(origin) && !u.startsWith(origin.replace('http', 'ws'))) foreign.push(u);
  });
  await page.goto(url + path);
  await page.waitForFunction(() => window.ugv && window.ugv.state().received > 0);
  return { browser, page, errors, foreign };
}

const ugv = (page) => page.evaluate(() => { const s = window.ugv.state(); delete s.toScreen; return s; });

/// Zooms out until every world point lies inside the map canvas; their page coordinates.
async function onMap(page, points) {
  const box = await page.locator('#map').boundingBox();
  for (let i = 0; i < 20; i += 1) {
    const screen = await page.evaluate((pts) => pts.map(([x, y]) => window.ugv.state().toScreen(x, y)), points);
    const inside = screen.every(([sx, sy]) => sx > 20 && sy > 20 && sx < box.width - 20 && sy < box.height - 20);
    if (inside) return screen.map(([sx, sy]) => [box.x + sx, box.y + sy]);
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.wheel(0, 300);
    await sleep(100);
  }
  throw new Error('the points never fitted on the map');
}

async function drive() {
  const out = {};
  const { browser, page, errors, foreign } = await open();
  // The marker follows /v1/state within a telemetry period (the rover is at rest here).
  const [page0, api0] = [await ugv(page), await state()];
  out.marker_at_rest_m = Math.hypot(page0.rover.x - api0.x_m, page0.rover.y - api0.y_m);

  // Four clicks, a preview, send, arm: tracked to the end.
  const points = [[1.0, 0.0], [2.0, 0.5], [2.5, 1.5], [2.5, 2.5]];
  for (const [px, py] of await onMap(page, points)) {
    await page.mouse.click(px, py);
    await sleep(50);
  }
  const clicked = (await ugv(page)).points;
  out.clicked_error_m = Math.max(...clicked.map((p, k) => Math.hypot(p.x - points[k][0], p.y - points[k][1])));
  out.clicked = clicked.length;
  // A fifth point: dragged 0.5 m east, then deleted by a right-click.
  const [[ax, ay], [bx, by]] = await onMap(page, [[1.5, 2.5], [2.0, 2.5]]);
  await page.mouse.click(ax, ay);
  await page.mouse.move(ax, ay);
  await page.mouse.down();
  await page.mouse.move(bx, by, { steps: 8 });
  await page.mouse.up();
  const dragged = (await ugv(page)).points[4];
  out.dragged_error_m = Math.hypot(dragged.x - 2.0, dragged.y - 2.5);
  await page.mouse.click(bx, by, { button: 'right' });
  out.after_right_click = (await ugv(page)).points.length;
  // A trajectory file (the square of configs/paths), previewed.
  await page.setInputFiles('#load', '../../configs/paths/square.json');
  await page.waitForFunction(() => document.querySelector('#answer').textContent.startsWith('Loaded'));
  await page.click('#preview');
  await page.waitForFunction(() => document.querySelector('#answer').textContent.startsWith('Preview'));
  out.file_preview_answer = await page.textContent('#answer');
  await page.click('#clear-points');
  for (const [px, py] of await onMap(page, points)) {
    await page.mouse.click(px, py);
    await sleep(50);
  }
  await page.click('#preview');
  await page.waitForFunction(() => window.ugv.state().preview > 0);
  out.preview_answer = await page.textContent('#answer');
  out.mode_after_preview = (await state()).mode;
  await page.click('#send');
  await page.waitForFunction(() => window.ugv.state().plan > 0);
  await page.click('#arm');
  // While tracking: the marker against /v1/state, and a screenshot for a reviewer.
  await until('tracking', 5000, async () => (await state()).mode === 'tracking');
  await sleep(1500);
  const lags = [];
  for (let k = 0; k < 10; k += 1) {
    const [s, p] = await Promise.all([state(), ugv(page)]);
    const v = Math.hypot(s.v_mps, 0);
    lags.push(Math.hypot(p.rover.x - s.x_m, p.rover.y - s.y_m) / Math.max(v, 1e-3));
    await sleep(100);
  }
  out.marker_lag_s = Math.max(...lags);
  if (args.screenshot) await page.screenshot({ path: args.screenshot, fullPage: true });
  const end = await until('finished', 60000, async () => { const s = await state(); return s.mode === 'finished' && s; });
  await sleep(300);
  const last = points[points.length - 1];
  out.end_error_m = Math.hypot(end.x_m - last[0], end.y_m - last[1]);
  const trail = (await ugv(page)).trailEnd;
  out.trail_end_error_m = Math.hypot(trail[0] - last[0], trail[1] - last[1]);

  // Teleop: drag the stick forward, release; then again, and hide the tab.
  const stick = await page.locator('#joystick').boundingBox();
  const [cx, cy] = [stick.x + stick.width / 2, stick.y + stick.height / 2];
  const push = async () => {
    await page.mouse.move(cx, cy);
    await page.mouse.down();
    await page.mouse.move(cx, cy - stick.height * 0.4, { steps: 5 });
  };
  await push();
  out.teleop_speed_mps = (await until('teleop motion', 5000, async () => { const s = await state(); return s.v_mps > 0.1 && s; })).v_mps;
  await page.mouse.up();
  let released = Date.now();
  await until('a stop after release', 5000, async () => Math.abs((await state()).v_mps) < 0.01);
  out.stop_after_release_s = (Date.now() - released) / 1000;
  await push();
  await until('teleop motion again', 5000, async () => (await state()).v_mps > 0.1);
  await page.evaluate(() => {
    Object.defineProperty(document, 'hidden', { value: true, configurable: true });
    document.dispatchEvent(new Event('visibilitychange'));
  });
  released = Date.now();
  await until('a stop when hidden', 5000, async () => Math.abs((await state()).v_mps) < 0.01);
  out.stop_after_hidden_s = (Date.now() - released) / 1000;
  await page.mouse.up();
  await page.evaluate(() => {
    Object.defineProperty(document, 'hidden', { value: false, configurable: true });
  });

  // The keyboard: W held drives forward, released stops.
  await page.mouse.click(10, 10);
  await page.keyboard.down('w');
  out.key_speed_mps = (await until('W drives', 5000, async () => { const s = await state(); return s.v_mps > 0.1 && s; })).v_mps;
  await page.keyboard.up('w');
  await until('a stop after W', 5000, async () => Math.abs((await state()).v_mps) < 0.01);

  // E-stop by button, then by Space; Reset clears it; a refused Arm says why.
  await page.click('#estop');
  out.after_estop_button = (await until('e-stop', 3000, async () => { const s = await state(); return s.mode === 'e_stopped' && s; })).mode;
  await page.click('#arm');
  await page.waitForFunction(() => document.querySelector('#answer').textContent.startsWith('Arm'));
  out.refused_arm_answer = await page.textContent('#answer');
  await page.click('#reset');
  out.after_reset = (await until('reset', 3000, async () => { const s = await state(); return s.mode === 'disarmed' && s; })).mode;
  await page.mouse.click(10, 10); // focus the page, not a control
  await page.keyboard.press('Space');
  out.after_space = (await until('e-stop by Space', 3000, async () => { const s = await state(); return s.mode === 'e_stopped' && s; })).mode;
  await page.click('#reset');
  await until('reset', 3000, async () => (await state()).mode === 'disarmed');
  // The parameters panel: a gain change goes through PATCH /v1/params.
  await page.click('#params-panel summary');
  await page.fill('#params input[name=K1]', '11');
  await page.dispatchEvent('#params input[name=K1]', 'change');
  out.k1_after_edit = await until('K1 = 11', 3000, async () => {
    const list = await (await fetch(`${url}/v1/params`)).json();
    const k1 = list.params.find(p => p.name === 'K1').value;
    return k1 === 11 && k1;
  });
  // A tablet: 768 px wide, nothing wider than the window.
  await page.setViewportSize({ width: 768, height: 1024 });
  await sleep(300);
  out.tablet_overflow_px = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  // A refused request (the 409 asked for above) is the API's answer, not a page error.
  out.console_errors = errors.filter(e => !e.includes('status of 409'));
  out.foreign_requests = foreign;
  await browser.close();
  return out;
}

async function token() {
  const out = {};
  const { browser, page, errors, foreign } = await open();
  out.asked = await page.isVisible('#token-dialog');
  await page.fill('#token-input', 'not-the-token');
  await page.click('#token-dialog button');
  await page.waitForFunction(() => document.querySelector('#token-dialog').open);
  await page.waitForFunction(() => document.querySelector('#token-error').textContent.length > 0);
  out.wrong_says = await page.textContent('#token-error');
  await page.fill('#token-input', args.token);
  await page.click('#token-dialog button');
  await page.waitForFunction(() => !document.querySelector('#token-dialog').open);
  await sleep(300);
  out.closed_after_right_token = !(await page.isVisible('#token-dialog'));
  await page.click('#arm');
  await page.waitForFunction(() => document.querySelector('#answer').textContent.startsWith('Arm'));
  out.arm_answer = await page.textContent('#answer');
  out.mode = (await state()).mode;
  // Teleop with the token: it travels as a WebSocket subprotocol, in no URL.
  const sockets = [];
  page.on('websocket', (ws) => sockets.push(ws.url()));
  const stick = await page.locator('#joystick').boundingBox();
  const [cx, cy] = [stick.x + stick.width / 2, stick.y + stick.height / 2];
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  await page.mouse.move(cx, cy - stick.height * 0.4, { steps: 5 });
  out.teleop_speed_mps = (await until('teleop motion', 5000, async () => { const s = await state(); return s.v_mps > 0.1 && s; })).v_mps;
  await page.mouse.up();
  out.websockets = sockets.length;
  out.token_in_a_url = sockets.some((u) => u.includes(args.token) || u.includes('token='));
  out.stored_for_the_tab = await page.evaluate(() => sessionStorage.getItem('ugv-token') !== null && localStorage.length === 0);
  out.console_errors = errors.filter(e => !e.includes('status of 401'));
  out.foreign_requests = foreign;
  await browser.close();
  return out;
}

async function bench() {
  const out = {};
  for (const rate of [50, 200]) {
    const { browser, page } = await open(`/?rate_hz=${rate}`);
    await sleep(31000); // the plots' 30 s window full

    const before = await ugv(page);
    const frames = await page.evaluate(() => new Promise((resolve) => {
      let n = 0;
      const t0 = performance.now();
      const tick = () => { n += 1; if (performance.now() - t0 < 5000) requestAnimationFrame(tick); else resolve(n / ((performance.now() - t0) / 1000)); };
      requestAnimationFrame(tick);
    }));
    const after = await ugv(page);
    const messages = after.received - before.received;
    out[`rate_${rate}`] = {
      fps: frames,
      messages_per_s: messages / 5,
      main_thread_ms_per_message: (after.busyMs - before.busyMs) / messages,
    };
    await browser.close();
  }
  return out;
}

const scenarios = { drive, token, bench };
const out = await scenarios[args.scenario]();
console.log(JSON.stringify(out));
