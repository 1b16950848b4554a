// The map: local metres (ENU: x east, y north) at equal scales on both axes, pan (drag the
// background), zoom (wheel, or pinch-free buttons), waypoints edited in place: click adds,
// drag moves, right-click or a long press deletes. Draws the planned and queued paths,
// the reference point, the rover as an oriented marker and its trail; a new plan is shown
// whole.

const HIT_PX = 12;
const LONG_PRESS_MS = 600;
const TRAIL_MAX = 20000;
const DRAWN_MAX = 1500;

export function createMap(canvas, onEdit) {
  const ctx = canvas.getContext('2d');
  const view = { cx: 0, cy: 0, scale: 60 }; // world centre, pixels per metre
  const m = {
    points: [],            // the waypoints being edited, [{x, y}]
    plan: null,            // {points: [[x, y]], waypoints: [[x, y]]} of the active trajectory
    preview: null,         // a dry-run plan, same shape
    queued: [],            // plans queued behind the active one
    rover: null,           // {x, y, theta}
    reference: null,       // {x, y}
    trail: [],
    view,
    drawMs: 0,
  };
  let dirty = true;
  let box = { w: 1, h: 1 }; // the canvas in CSS pixels, as last measured
  const redraw = () => { dirty = true; };

  const size = () => {
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(r.width * dpr) || canvas.height !== Math.round(r.height * dpr)) {
      canvas.width = Math.round(r.width * dpr);
      canvas.height = Math.round(r.height * dpr);
    }
    box = { w: r.width, h: r.height };
    return { w: r.width, h: r.height, dpr };
  };
  size();
  m.toScreen = (x, y) => [box.w / 2 + (x - view.cx) * view.scale, box.h / 2 - (y - view.cy) * view.scale];
  m.toWorld = (sx, sy) => [view.cx + (sx - box.w / 2) / view.scale, view.cy - (sy - box.h / 2) / view.scale];

  m.fit = () => {
    const xs = [], ys = [];
    const add = (x, y) => { xs.push(x); ys.push(y); };
    if (m.rover) add(m.rover.x, m.rover.y);
    m.points.forEach(p => add(p.x, p.y));
    (m.plan?.points || []).forEach(([x, y]) => add(x, y));
    (m.preview?.points || []).forEach(([x, y]) => add(x, y));
    if (!xs.length) return;
    const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
    const { w, h } = size();
    view.cx = (x0 + x1) / 2;
    view.cy = (y0 + y1) / 2;
    view.scale = Math.min(w / Math.max(x1 - x0 + 2, 2), h / Math.max(y1 - y0 + 2, 2));
    redraw();
  };

  m.setRover = (pose) => {
    m.rover = pose;
    const last = m.trail[m.trail.length - 1];
    if (!last || Math.hypot(last[0] - pose.x, last[1] - pose.y) > 0.002) {
      m.trail.push([pose.x, pose.y]);
      if (m.trail.length > TRAIL_MAX) m.trail.splice(0, m.trail.length - TRAIL_MAX);
    }
    redraw();
  };
  m.setReference = (r) => { m.reference = r; redraw(); };
  m.setPlan = (plan) => {
    m.plan = plan;
    if (plan) m.fit(); // a new plan: show all of it and the rover
    redraw();
  };
  m.setPreview = (plan) => { m.preview = plan; redraw(); };
  m.setQueued = (plans) => { m.queued = plans; redraw(); };
  m.clearPoints = () => { m.points = []; m.preview = null; onEdit(); redraw(); };

  const hit = (sx, sy) => m.points.findIndex(p => {
    const [px, py] = m.toScreen(p.x, p.y);
    return Math.hypot(px - sx, py - sy) <= HIT_PX;
  });
  const local = (e) => {
    const r = canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  };
  const remove = (i) => { m.points.splice(i, 1); m.preview = null; onEdit(); redraw(); };

  let drag = null;
  canvas.addEventListener('pointerdown', (e) => {
    if (e.button === 2) return;
    const [sx, sy] = local(e);
    const i = hit(sx, sy);
    canvas.setPointerCapture(e.pointerId);
    drag = { i, sx, sy, moved: false, cx: view.cx, cy: view.cy, timer: null };
    if (i >= 0) drag.timer = setTimeout(() => { remove(i); drag = null; }, LONG_PRESS_MS);
  });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const [sx, sy] = local(e);
    if (Math.hypot(sx - drag.sx, sy - drag.sy) > 4) {
      drag.moved = true;
      clearTimeout(drag.timer);
    }
    if (!drag.moved) return;
    if (drag.i >= 0) {
      const [x, y] = m.toWorld(sx, sy);
      m.points[drag.i] = { x, y };
      m.preview = null;
    } else {
      view.cx = drag.cx - (sx - drag.sx) / view.scale;
      view.cy = drag.cy + (sy - drag.sy) / view.scale;
    }
    redraw();
  });
  canvas.addEventListener('pointerup', (e) => {
    if (!drag) return;
    clearTimeout(drag.timer);
    const [sx, sy] = local(e);
    if (drag.i >= 0 && drag.moved) onEdit();
    if (drag.i < 0 && !drag.moved) {
      const [x, y] = m.toWorld(sx, sy);
      m.points.push({ x, y });
      m.preview = null;
      onEdit();
      redraw();
    }
    drag = null;
  });
  canvas.addEventListener('contextmenu', (e) => {
    e.preventDefault();
    const [sx, sy] = local(e);
    const i = hit(sx, sy);
    if (i >= 0) remove(i);
  });
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    const [sx, sy] = local(e);
    const [x, y] = m.toWorld(sx, sy);
    view.scale = Math.min(5000, Math.max(2, view.scale * Math.exp(-e.deltaY * 0.0015)));
    const [x2, y2] = m.toWorld(sx, sy);
    view.cx += x - x2;
    view.cy += y - y2;
    redraw();
  }, { passive: false });

  const polyline = (pts, style, width, dash = []) => {
    if (!pts || pts.length < 2) return;
    ctx.strokeStyle = style;
    ctx.lineWidth = width;
    ctx.setLineDash(dash);
    ctx.beginPath();
    // At most DRAWN_MAX vertices a line, the last one always.
    const stride = Math.ceil(pts.length / DRAWN_MAX);
    for (let k = 0; k < pts.length; k += stride) {
      const [sx, sy] = m.toScreen(pts[k][0], pts[k][1]);
      k ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy);
    }
    const [lx, ly] = m.toScreen(...pts[pts.length - 1]);
    ctx.lineTo(lx, ly);
    ctx.stroke();
    ctx.setLineDash([]);
  };
  const dot = (x, y, r, fill) => {
    const [sx, sy] = m.toScreen(x, y);
    ctx.fillStyle = fill;
    ctx.beginPath();
    ctx.arc(sx, sy, r, 0, 2 * Math.PI);
    ctx.fill();
  };
  const grid = (w, h) => {
    const step = [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100].find(s => s * view.scale >= 40) || 100;
    const [x0, y1] = m.toWorld(0, 0);
    const [x1, y0] = m.toWorld(w, h);
    ctx.strokeStyle = '#1d252d';
    ctx.lineWidth = 1;
    ctx.fillStyle = '#56616c';
    ctx.font = '11px system-ui';
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [sx] = m.toScreen(x, 0);
      ctx.beginPath(); ctx.moveTo(sx, 0); ctx.lineTo(sx, h); ctx.stroke();
      ctx.fillText(`${+x.toFixed(2)} m`, sx + 2, h - 4);
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, sy] = m.toScreen(0, y);
      ctx.beginPath(); ctx.moveTo(0, sy); ctx.lineTo(w, sy); ctx.stroke();
      ctx.fillText(`${+y.toFixed(2)} m`, 2, sy - 2);
    }
  };
  const draw = () => {
    const { w, h, dpr } = size();
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    grid(w, h);
    m.queued.forEach(q => polyline(q.points, '#8a6bd6', 2, [6, 4]));
    if (m.plan) {
      polyline(m.plan.points, '#4aa3ff', 2);
      m.plan.waypoints.forEach(([x, y]) => dot(x, y, 3, '#4aa3ff'));
    }
    if (m.preview) polyline(m.preview.points, '#f0c14b', 2, [4, 3]);
    polyline(m.trail, '#3ddc84', 1.5);
    polyline(m.points.map(p => [p.x, p.y]), '#f0c14b55', 1, [2, 4]);
    m.points.forEach((p, k) => {
      dot(p.x, p.y, 7, '#f0c14b');
      const [sx, sy] = m.toScreen(p.x, p.y);
      ctx.fillStyle = '#101418';
      ctx.font = 'bold 10px system-ui';
      ctx.fillText(String(k + 1), sx - 3, sy + 3.5);
    });
    if (m.reference) dot(m.reference.x, m.reference.y, 4, '#ff5c8a');
    if (m.rover) {
      const [sx, sy] = m.toScreen(m.rover.x, m.rover.y);
      const s = Math.min(24, Math.max(9, 0.3 * view.scale));
      ctx.save();
      ctx.translate(sx, sy);
      ctx.rotate(-m.rover.theta);
      ctx.fillStyle = '#3ddc84';
      ctx.beginPath();
      ctx.moveTo(s, 0); ctx.lineTo(-0.6 * s, 0.55 * s); ctx.lineTo(-0.3 * s, 0); ctx.lineTo(-0.6 * s, -0.55 * s);
      ctx.closePath();
      ctx.fill();
      ctx.restore();
    }
  };
  const frame = () => {
    if (dirty) {
      dirty = false;
      const t0 = performance.now();
      draw();
      m.drawMs += performance.now() - t0;
    }
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  window.addEventListener('resize', redraw);
  return m;
}
