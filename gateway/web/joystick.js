// Teleop: an on-screen joystick (mouse and touch) and WASD / arrow keys, sent as (v, ω)
// setpoints over the /v1/teleop WebSocket at 20 Hz while held. Dead man: releasing the
// stick or the keys sends zero at once, and so does the page losing focus or being hidden;
// the gateway stops the rover on its own if setpoints stop (its teleop deadline).

const SEND_HZ = 20;

export function createJoystick(canvas, connect, limits) {
  const ctx = canvas.getContext('2d');
  const state = { x: 0, y: 0, active: false, keys: new Set(), sent: 0 };
  let socket = null;

  const setpoint = () => {
    const { max_speed_mps: v, max_angular_rate_radps: w } = limits();
    let x = state.x, y = state.y;
    if (state.keys.size) {
      y = (state.keys.has('up') ? 1 : 0) - (state.keys.has('down') ? 1 : 0);
      x = (state.keys.has('right') ? 1 : 0) - (state.keys.has('left') ? 1 : 0);
    }
    return { v_mps: y * v, omega_radps: -x * w };
  };
  const send = (sp) => {
    if (!socket || socket.readyState !== WebSocket.OPEN) {
      if (!socket || socket.readyState > 1) socket = connect();
      return;
    }
    socket.send(JSON.stringify(sp));
    state.sent += 1;
  };
  const held = () => state.active || state.keys.size > 0;
  const zero = () => {
    state.x = state.y = 0;
    state.active = false;
    state.keys.clear();
    send({ v_mps: 0, omega_radps: 0 });
    draw();
  };
  setInterval(() => { if (held()) send(setpoint()); }, 1000 / SEND_HZ);

  const draw = () => {
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    canvas.width = r.width * dpr;
    canvas.height = r.height * dpr;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const R = r.width / 2;
    ctx.clearRect(0, 0, r.width, r.height);
    ctx.strokeStyle = '#3a4652';
    ctx.beginPath(); ctx.arc(R, R, R - 2, 0, 2 * Math.PI); ctx.stroke();
    ctx.fillStyle = held() ? '#4aa3ff' : '#2b343e';
    ctx.beginPath(); ctx.arc(R + state.x * (R - 24), R - state.y * (R - 24), 22, 0, 2 * Math.PI); ctx.fill();
  };
  const move = (e) => {
    const r = canvas.getBoundingClientRect();
    const R = r.width / 2;
    let x = (e.clientX - r.left - R) / (R - 24), y = -(e.clientY - r.top - R) / (R - 24);
    const n = Math.hypot(x, y);
    if (n > 1) { x /= n; y /= n; }
    state.x = x; state.y = y;
    draw();
  };
  canvas.addEventListener('pointerdown', (e) => {
    canvas.setPointerCapture(e.pointerId);
    state.active = true;
    move(e);
    send(setpoint());
  });
  canvas.addEventListener('pointermove', (e) => { if (state.active) move(e); });
  for (const ev of ['pointerup', 'pointercancel', 'lostpointercapture']) {
    canvas.addEventListener(ev, () => { if (state.active) zero(); });
  }
  const KEYS = { w: 'up', arrowup: 'up', s: 'down', arrowdown: 'down', a: 'left', arrowleft: 'left', d: 'right', arrowright: 'right' };
  window.addEventListener('keydown', (e) => {
    const k = KEYS[e.key.toLowerCase()];
    if (!k || e.target.closest('input, textarea')) return;
    e.preventDefault();
    if (!state.keys.has(k)) { state.keys.add(k); send(setpoint()); draw(); }
  });
  window.addEventListener('keyup', (e) => {
    const k = KEYS[e.key.toLowerCase()];
    if (!k || !state.keys.has(k)) return;
    state.keys.delete(k);
    if (state.keys.size) send(setpoint()); else zero();
  });
  window.addEventListener('blur', () => { if (held()) zero(); });
  document.addEventListener('visibilitychange', () => { if (document.hidden && held()) zero(); });
  draw();
  return { state, zero, reconnect: () => { if (socket) socket.close(); socket = null; } };
}
