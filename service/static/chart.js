// Energy per term against the iteration on a log scale (the paper's Figure 5b), drawn on a <canvas>:
// a few dozen lines of 2D canvas beat shipping a charting library for one kind of plot.

export const TERM_COLOURS = {
  total: '#1b1b1b', shape: '#2f6fdb', volume: '#8e44ad', repulsion: '#d62828', attraction: '#2a9d3f',
};
const FALLBACK = ['#e76f51', '#264653', '#f4a261', '#6d597a'];

// Size the backing store to the element's CSS size × devicePixelRatio so lines stay crisp on any screen.
function fitCanvas(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * ratio));
  const h = Math.max(1, Math.round(canvas.clientHeight * ratio));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  return { ctx, width: canvas.clientWidth, height: canvas.clientHeight };
}

const superscript = (n) => String(n).split('').map((c) => '⁻⁰¹²³⁴⁵⁶⁷⁸⁹'['-0123456789'.indexOf(c)]).join('');

// curves: {iterations: [..], terms: {name: [..]}} (GET /v1/jobs/{id}/energy). maxIterations fixes the x range
// while the job runs, so the curves grow to the right instead of the axis rescaling every update.
export function drawEnergyChart(canvas, curves, maxIterations = 0) {
  const { ctx, width, height } = fitCanvas(canvas);
  ctx.clearRect(0, 0, width, height);
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, width, height);
  const pad = { left: 56, right: 110, top: 12, bottom: 34 };
  const plotW = width - pad.left - pad.right, plotH = height - pad.top - pad.bottom;
  const iterations = curves?.iterations || [];
  const terms = Object.entries(curves?.terms || {});
  ctx.font = '12px system-ui, sans-serif';
  if (!iterations.length || plotW < 20 || plotH < 20) {
    ctx.fillStyle = '#666';
    ctx.fillText('waiting for the first iterations…', pad.left, pad.top + 20);
    return false;
  }
  // log scale: only positive values can be drawn (repulsion is 0 once nothing penetrates)
  let lo = Infinity, hi = -Infinity;
  for (const [, values] of terms) for (const v of values) if (v > 0) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!Number.isFinite(lo)) { lo = 1e-6; hi = 1; }
  let e0 = Math.floor(Math.log10(lo)), e1 = Math.ceil(Math.log10(hi));
  if (e1 === e0) e1 += 1;
  const xMax = Math.max(maxIterations, iterations[iterations.length - 1], 1);
  const x = (i) => pad.left + (i / xMax) * plotW;
  const y = (v) => pad.top + (1 - (Math.log10(v) - e0) / (e1 - e0)) * plotH;

  // grid and axes
  ctx.strokeStyle = '#e3e3e3'; ctx.fillStyle = '#555'; ctx.lineWidth = 1;
  const step = Math.max(1, Math.ceil((e1 - e0) / 6));
  for (let e = e0; e <= e1; e += step) {
    ctx.beginPath(); ctx.moveTo(pad.left, y(10 ** e)); ctx.lineTo(pad.left + plotW, y(10 ** e)); ctx.stroke();
    ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
    ctx.fillText(`10${superscript(e)}`, pad.left - 6, y(10 ** e));
  }
  const xStep = niceStep(xMax / 6);
  ctx.textAlign = 'center'; ctx.textBaseline = 'top';
  for (let i = 0; i <= xMax; i += xStep) {
    ctx.beginPath(); ctx.moveTo(x(i), pad.top); ctx.lineTo(x(i), pad.top + plotH); ctx.stroke();
    ctx.fillText(String(i), x(i), pad.top + plotH + 4);
  }
  ctx.fillText('iteration', pad.left + plotW / 2, pad.top + plotH + 18);
  ctx.strokeStyle = '#888';
  ctx.strokeRect(pad.left, pad.top, plotW, plotH);

  // one polyline per term; a zero breaks the line
  ctx.save();
  ctx.beginPath(); ctx.rect(pad.left, pad.top, plotW, plotH); ctx.clip();
  terms.forEach(([name, values], k) => {
    ctx.strokeStyle = TERM_COLOURS[name] || FALLBACK[k % FALLBACK.length];
    ctx.lineWidth = name === 'total' ? 2.5 : 1.6;
    ctx.beginPath();
    let pen = false;
    values.forEach((v, j) => {
      if (!(v > 0)) { pen = false; return; }
      if (pen) ctx.lineTo(x(iterations[j]), y(v)); else ctx.moveTo(x(iterations[j]), y(v));
      pen = true;
    });
    ctx.stroke();
  });
  ctx.restore();

  // legend at the right, with each term's latest value
  ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
  terms.forEach(([name, values], k) => {
    const ly = pad.top + 10 + k * 20;
    ctx.fillStyle = TERM_COLOURS[name] || FALLBACK[k % FALLBACK.length];
    ctx.fillRect(pad.left + plotW + 10, ly - 2, 14, 4);
    ctx.fillStyle = '#222';
    ctx.fillText(name, pad.left + plotW + 30, ly);
  });
  return true;
}

function niceStep(raw) {
  const p = 10 ** Math.floor(Math.log10(Math.max(raw, 1)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

// Per-frame quality of a sequence under its timeline: one row per series, each on its own scale (0 to its largest
// value, or to ``floor`` for a share in %, drawn down from 100), the frames along x, a line at the frame shown.
// series: [{label, unit, points: [[frame, value], ...], colour, floor?}]. Returns the rows that had points.
export function drawFrameChart(canvas, series, frames, current) {
  const { ctx, width, height } = fitCanvas(canvas);
  ctx.clearRect(0, 0, width, height);
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, width, height);
  const pad = { left: 150, right: 70, top: 4, bottom: 16 };
  const plotW = width - pad.left - pad.right;
  const rowH = (height - pad.top - pad.bottom) / Math.max(1, series.length);
  ctx.font = '11px system-ui, sans-serif';
  if (frames < 1 || plotW < 20) return 0;
  const x = (k) => pad.left + (frames > 1 ? k / (frames - 1) : 0.5) * plotW;
  let rows = 0;
  series.forEach((s, r) => {
    const top = pad.top + r * rowH, bottom = top + rowH - 4;
    ctx.fillStyle = '#333'; ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
    ctx.fillText(s.label, pad.left - 8, top + rowH / 2);
    ctx.strokeStyle = '#e3e3e3'; ctx.lineWidth = 1;
    ctx.strokeRect(pad.left, top, plotW, bottom - top);
    ctx.textAlign = 'left';
    if (!s.points.length) {
      ctx.fillStyle = '#888';
      ctx.fillText(frames && s.floor ? 'none in this sequence, or not measured yet' : 'not measured yet', pad.left + 6,
                   top + rowH / 2);
      return;
    }
    rows += 1;
    const values = s.points.map(([, v]) => v);
    // a share (%) reads from 100 down to its lowest; a count or a length from 0 up to its largest
    const lo = s.floor != null ? Math.min(...values, s.floor - 1) : 0;
    const hi = s.floor != null ? s.floor : Math.max(...values, 1e-9);
    const y = (v) => bottom - ((v - lo) / (hi - lo || 1)) * (bottom - top - 2);
    ctx.strokeStyle = s.colour; ctx.fillStyle = s.colour; ctx.lineWidth = 1.6;
    ctx.beginPath();
    s.points.forEach(([k, v], j) => (j ? ctx.lineTo(x(k), y(v)) : ctx.moveTo(x(k), y(v))));
    ctx.stroke();
    for (const [k, v] of s.points) ctx.fillRect(x(k) - 1.5, y(v) - 1.5, 3, 3);
    ctx.fillStyle = '#555';
    const fmt = (v) => `${Number.isInteger(v) ? v : v.toFixed(v < 10 ? 2 : 0)}${s.unit ? ` ${s.unit}` : ''}`;
    ctx.fillText(s.floor != null ? `≥ ${fmt(Math.min(...values))}` : `≤ ${fmt(Math.max(...values))}`,
                 pad.left + plotW + 6, top + rowH / 2);
  });
  // frame ticks and the cursor
  ctx.fillStyle = '#555'; ctx.textAlign = 'center'; ctx.textBaseline = 'top';
  const step = niceStep(frames / 8);
  for (let k = 0; k < frames; k += step) ctx.fillText(String(k + 1), x(k), height - pad.bottom + 3);
  ctx.strokeStyle = '#1f5fc4'; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x(current), pad.top); ctx.lineTo(x(current), height - pad.bottom); ctx.stroke();
  return rows;
}
