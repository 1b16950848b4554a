// Strip charts over a moving window (30 s by default): one canvas per plot, several series
// each, optional limit lines; hovering shows every series' value at that instant. Samples
// are appended as telemetry arrives and drawn at most once per animation frame, so a fast
// stream never backs up.

const COLORS = ['#4aa3ff', '#f0c14b', '#ff5c8a', '#3ddc84'];

export function createPlots(container, specs, windowS = 30) {
  const plots = specs.map((spec) => {
    const box = document.createElement('div');
    box.className = 'plot';
    const title = document.createElement('h2');
    title.textContent = spec.title;
    const canvas = document.createElement('canvas');
    box.append(title, canvas);
    container.append(box);
    const p = { spec, canvas, title, t: [], v: spec.series.map(() => []), hover: null, dirty: true };
    canvas.addEventListener('pointermove', (e) => {
      const r = canvas.getBoundingClientRect();
      p.hover = (e.clientX - r.left) / r.width;
      p.dirty = true;
    });
    canvas.addEventListener('pointerleave', () => { p.hover = null; p.dirty = true; });
    return p;
  });

  const push = (t, state) => {
    for (const p of plots) {
      p.t.push(t);
      p.spec.series.forEach((s, k) => p.v[k].push(s.get(state)));
      // Old samples leave in batches, not one splice a message.
      if (p.t[0] < t - windowS - 1) {
        const cut = p.t.findIndex(x => x >= t - windowS);
        p.t.splice(0, cut);
        p.v.forEach(a => a.splice(0, cut));
      }
      p.dirty = true;
    }
  };

  const draw = (p) => {
    const { canvas, t, v, spec } = p;
    const r = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(r.width * dpr)) canvas.width = Math.round(r.width * dpr);
    if (canvas.height !== Math.round(r.height * dpr)) canvas.height = Math.round(r.height * dpr);
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const [w, h] = [r.width, r.height];
    ctx.clearRect(0, 0, w, h);
    if (!t.length) return;
    const t1 = t[t.length - 1], t0 = t1 - windowS;
    const limits = spec.limits ? spec.limits() : [];
    let lo = Infinity, hi = -Infinity;
    v.forEach(a => a.forEach(x => { if (Number.isFinite(x)) { lo = Math.min(lo, x); hi = Math.max(hi, x); } }));
    limits.forEach(x => { lo = Math.min(lo, x); hi = Math.max(hi, x); });
    if (!Number.isFinite(lo)) return;
    if (hi - lo < 1e-9) { hi += 1e-3; lo -= 1e-3; }
    const pad = 0.08 * (hi - lo);
    lo -= pad; hi += pad;
    const X = (x) => ((x - t0) / windowS) * w;
    const Y = (y) => h - ((y - lo) / (hi - lo)) * h;
    ctx.strokeStyle = '#1d252d';
    ctx.beginPath(); ctx.moveTo(0, Y(0)); ctx.lineTo(w, Y(0)); ctx.stroke();
    ctx.setLineDash([5, 4]);
    ctx.strokeStyle = '#d6282888';
    limits.forEach(x => { ctx.beginPath(); ctx.moveTo(0, Y(x)); ctx.lineTo(w, Y(x)); ctx.stroke(); });
    ctx.setLineDash([]);
    // About one vertex per pixel of width: a full window at 200 Hz is 6 000 samples.
    const stride = Math.max(1, Math.floor(t.length / w));
    v.forEach((a, k) => {
      ctx.strokeStyle = COLORS[k % COLORS.length];
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      for (let i = 0; i < a.length; i += stride) {
        i ? ctx.lineTo(X(t[i]), Y(a[i])) : ctx.moveTo(X(t[i]), Y(a[i]));
      }
      ctx.lineTo(X(t[t.length - 1]), Y(a[a.length - 1]));
      ctx.stroke();
    });
    ctx.font = '11px system-ui';
    ctx.fillStyle = '#8b96a1';
    ctx.fillText(hi.toPrecision(3), 2, 11);
    ctx.fillText(lo.toPrecision(3), 2, h - 3);
    let i = t.length - 1;
    if (p.hover !== null) {
      const at = t0 + p.hover * windowS;
      i = Math.max(0, t.findIndex(x => x >= at));
      ctx.strokeStyle = '#ffffff44';
      ctx.beginPath(); ctx.moveTo(X(t[i]), 0); ctx.lineTo(X(t[i]), h); ctx.stroke();
    }
    const text = spec.series.map((s, k) => `${s.label} ${fmt(v[k][i])}`).join('  ');
    p.title.textContent = `${spec.title} — ${text}${p.hover !== null ? ` (t = ${t[i].toFixed(2)} s)` : ''}`;
  };

  let drawMs = 0;
  const frame = () => {
    const t0 = performance.now();
    plots.forEach(p => { if (p.dirty) { p.dirty = false; draw(p); } });
    drawMs += performance.now() - t0;
    requestAnimationFrame(frame);
  };
  requestAnimationFrame(frame);
  return { push, plots, drawMs: () => drawMs };
}

function fmt(x) {
  if (!Number.isFinite(x)) return '—';
  return Math.abs(x) >= 100 ? x.toFixed(1) : x.toPrecision(3);
}
