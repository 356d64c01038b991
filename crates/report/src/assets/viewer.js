// The viewer's script: plain JavaScript, no library, no network. It reads
// window.MVASSOC_VIEWER (viewer_data.js, written by mvassoc-report's
// viewer.rs) and draws the views as SVG (boxes in native pixels through the
// viewBox) and the map on a canvas.
(function () {
  'use strict';
  const D = window.MVASSOC_VIEWER;
  const $ = (id) => document.getElementById(id);
  if (!D) {
    document.body.insertAdjacentHTML('afterbegin', '<p class="error">viewer_data.js did not load: it must lie beside viewer.html.</p>');
    return;
  }
  const SVG = 'http://www.w3.org/2000/svg';
  const W = D.image_size[0];
  const H = D.image_size[1];
  const GAP = Math.round(W / 40);
  const state = { t: 0, selected: null, truth: false, pair: null, timer: null };

  // Distinct hues by id (the golden angle), dark enough for a white outline.
  const colour = (id) => 'hsl(' + ((id * 137.508) % 360).toFixed(1) + ', 80%, 45%)';
  const el = (tag, attrs, parent) => {
    const e = document.createElementNS(SVG, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  };
  const pct = (v) => (typeof v === 'number' ? (100 * v).toFixed(2) + ' %' : '-');

  // Each identity's track: [frame index, x, y] in frame order.
  const tracks = new Map();
  D.frames.forEach((f, t) => {
    for (const p of f.people) {
      if (!p.ground) continue;
      if (!tracks.has(p.id)) tracks.set(p.id, []);
      tracks.get(p.id).push([t, p.ground[0], p.ground[1]]);
    }
  });
  const singleView = new Set(D.single_view_ids);

  // Whether a box's association is right: every other box of its identity
  // is the same annotated person, and no other identity holds that person
  // in another view (a join left out). A false alarm is right alone.
  function boxRight(frame, person, cam) {
    const t = person.boxes[cam].truth;
    for (const c in person.boxes) {
      if (c !== cam && (t === null || person.boxes[c].truth !== t)) return false;
    }
    if (t === null) return true;
    for (const q of frame.people) {
      if (q.id === person.id) continue;
      for (const c in q.boxes) if (c !== cam && q.boxes[c].truth === t) return false;
    }
    return true;
  }

  function classes(id) {
    if (state.selected === null) return '';
    return id === state.selected ? ' selected' : ' dim';
  }

  // One camera's view into `g` at x offset `ox` (native pixels).
  function drawView(g, cam, frame, ox) {
    const key = String(cam);
    const src = frame.images[key];
    if (src) el('image', { href: src, x: ox, y: 0, width: W, height: H, preserveAspectRatio: 'none' }, g);
    else el('rect', { x: ox, y: 0, width: W, height: H, fill: '#c8c8c8' }, g);
    const fs = Math.max(12, Math.round(W / 55));
    for (const p of frame.people) {
      const b = p.boxes[key];
      if (!b) continue;
      const [x0, y0, x1, y1] = b.b;
      let cls = 'box' + classes(p.id);
      let label = String(p.id);
      if (state.truth) {
        cls += boxRight(frame, p, key) ? ' right' : ' wrong';
        if (b.truth === null) label += ' FA';
      }
      const r = el('rect', { class: cls, x: ox + x0, y: y0, width: Math.max(1, x1 - x0), height: Math.max(1, y1 - y0), stroke: colour(p.id) }, g);
      r.dataset.camera = key;
      r.dataset.id = String(p.id);
      r.dataset.frame = String(frame.frame);
      r.dataset.box = JSON.stringify(b.b);
      const tip = el('title', {}, r);
      tip.textContent = 'id ' + p.id + ', camera ' + cam + (b.truth !== null ? ', annotated person ' + b.truth : '') + (singleView.has(p.id) ? ' (single-view id)' : '');
      r.addEventListener('click', (ev) => {
        ev.stopPropagation();
        select(p.id);
      });
      const tx = el('text', { class: 'label' + classes(p.id), x: ox + x0, y: Math.max(fs, y0 - 4), 'font-size': fs, fill: colour(p.id) }, g);
      tx.textContent = label;
    }
  }

  // The two views of a pair side by side, the boxes of one identity linked
  // foot to foot; with the ground truth, green when right, red when wrong,
  // dashed red for one annotated person left in two identities.
  function drawLinks(g, a, b, frame) {
    const ka = String(a);
    const kb = String(b);
    const foot = (bx, ox) => [ox + (bx[0] + bx[2]) / 2, bx[3]];
    for (const p of frame.people) {
      if (!p.boxes[ka] || !p.boxes[kb]) continue;
      const [xa, ya] = foot(p.boxes[ka].b, 0);
      const [xb, yb] = foot(p.boxes[kb].b, W + GAP);
      const ta = p.boxes[ka].truth;
      const ok = ta !== null && ta === p.boxes[kb].truth;
      const stroke = state.truth ? (ok ? '#13a10e' : '#e81123') : colour(p.id);
      const l = el('line', { class: 'link' + classes(p.id), x1: xa, y1: ya, x2: xb, y2: yb, stroke: stroke }, g);
      l.dataset.id = String(p.id);
    }
    if (!state.truth) return;
    for (const p of frame.people) {
      const pa = p.boxes[ka];
      if (!pa || pa.truth === null) continue;
      for (const q of frame.people) {
        const qb = q.boxes[kb];
        if (q.id === p.id || !qb || qb.truth !== pa.truth) continue;
        const [xa, ya] = foot(pa.b, 0);
        const [xb, yb] = foot(qb.b, W + GAP);
        el('line', { class: 'link missed', x1: xa, y1: ya, x2: xb, y2: yb, stroke: '#e81123' }, g);
      }
    }
  }

  function renderViews() {
    const frame = D.frames[state.t];
    const box = $('views');
    box.textContent = '';
    box.classList.toggle('pair', state.pair !== null);
    if (state.pair) {
      const [a, b] = state.pair;
      const fig = document.createElement('figure');
      fig.className = 'view';
      const cap = document.createElement('figcaption');
      cap.textContent = 'C' + a + ' (left) and C' + b + ' (right), frame ' + frame.frame + ': lines join the boxes given one identity';
      fig.appendChild(cap);
      const svg = el('svg', { viewBox: '0 0 ' + (2 * W + GAP) + ' ' + H }, fig);
      drawView(svg, a, frame, 0);
      drawView(svg, b, frame, W + GAP);
      drawLinks(svg, a, b, frame);
      box.appendChild(fig);
      return;
    }
    for (const c of D.cameras) {
      const fig = document.createElement('figure');
      fig.className = 'view';
      fig.dataset.camera = String(c.number);
      const cap = document.createElement('figcaption');
      const n = frame.people.filter((p) => p.boxes[String(c.number)]).length;
      cap.textContent = 'C' + c.number + ', frame ' + frame.frame + ': ' + n + (n === 1 ? ' box' : ' boxes');
      fig.appendChild(cap);
      const svg = el('svg', { viewBox: '0 0 ' + W + ' ' + H }, fig);
      drawView(svg, c.number, frame, 0);
      box.appendChild(fig);
    }
  }

  // The map's world window and the world -> canvas transform (Y up, as map.png).
  const canvas = $('map');
  const ctx = canvas.getContext('2d');
  const view = (function () {
    let xs = [];
    let ys = [];
    for (const pts of tracks.values()) for (const [, x, y] of pts) { xs.push(x); ys.push(y); }
    let x0, x1, y0, y1;
    if (D.grid) {
      [x0, x1, y0, y1] = D.grid;
      const m = 0.35 * Math.max(x1 - x0, y1 - y0);
      for (const c of D.cameras) {
        if (!c.centre) continue;
        x0 = Math.min(x0, Math.max(c.centre[0], D.grid[0] - m));
        x1 = Math.max(x1, Math.min(c.centre[0], D.grid[1] + m));
        y0 = Math.min(y0, Math.max(c.centre[1], D.grid[2] - m));
        y1 = Math.max(y1, Math.min(c.centre[1], D.grid[3] + m));
      }
    } else if (xs.length) {
      x0 = Math.min(...xs); x1 = Math.max(...xs); y0 = Math.min(...ys); y1 = Math.max(...ys);
    } else {
      x0 = 0; x1 = 1; y0 = 0; y1 = 1;
    }
    const sx = Math.max(x1 - x0, 1e-9);
    const sy = Math.max(y1 - y0, 1e-9);
    x0 -= 0.05 * sx; x1 += 0.05 * sx; y0 -= 0.05 * sy; y1 += 0.05 * sy;
    const pad = 46;
    const w = canvas.width;
    const h = Math.round(Math.min(1000, Math.max(300, pad * 2 + (w - 2 * pad) * (y1 - y0) / (x1 - x0))));
    canvas.height = h;
    const s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
    return { x0, x1, y0, y1, pad, s, h, X: (x) => pad + (x - x0) * s, Y: (y) => h - pad - (y - y0) * s };
  })();

  function ticks(lo, hi) {
    const step = Math.pow(10, Math.floor(Math.log10((hi - lo) / 4)));
    const k = [1, 2, 5, 10].find((m) => (hi - lo) / (m * step) <= 6) * step;
    const out = [];
    for (let v = Math.ceil(lo / k) * k; v <= hi; v += k) out.push(v);
    return out;
  }

  function renderMap() {
    const { X, Y, pad, h } = view;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    ctx.font = '11px sans-serif';
    ctx.fillStyle = '#555';
    ctx.strokeStyle = '#999';
    ctx.lineWidth = 1;
    ctx.strokeRect(pad, pad, canvas.width - 2 * pad, h - 2 * pad);
    ctx.textAlign = 'center';
    for (const v of ticks(view.x0, view.x1)) { if (X(v) <= canvas.width - pad) ctx.fillText(String(Math.round(v * 100) / 100), X(v), h - pad + 14); }
    ctx.textAlign = 'right';
    for (const v of ticks(view.y0, view.y1)) { if (Y(v) >= pad) ctx.fillText(String(Math.round(v * 100) / 100), pad - 4, Y(v) + 4); }
    ctx.textAlign = 'center';
    ctx.fillText('X (' + D.unit + ')', canvas.width / 2, h - 8);
    ctx.save();
    ctx.translate(12, h / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.fillText('Y (' + D.unit + ')', 0, 0);
    ctx.restore();
    ctx.save();
    ctx.beginPath();
    ctx.rect(pad, pad, canvas.width - 2 * pad, h - 2 * pad);
    ctx.clip();
    if (D.grid) {
      ctx.fillStyle = '#ececec';
      ctx.fillRect(X(D.grid[0]), Y(D.grid[3]), (D.grid[1] - D.grid[0]) * view.s, (D.grid[3] - D.grid[2]) * view.s);
    }
    const shown = state.pair ? new Set(state.pair) : null;
    for (const c of D.cameras) {
      if (!c.footprint.length) continue;
      ctx.strokeStyle = shown && !shown.has(c.number) ? 'rgba(90,90,200,0.15)' : 'rgba(90,90,200,0.6)';
      ctx.beginPath();
      c.footprint.forEach(([x, y], i) => (i ? ctx.lineTo(X(x), Y(y)) : ctx.moveTo(X(x), Y(y))));
      ctx.closePath();
      ctx.stroke();
    }
    // Tracks up to this frame; the selected one whole and bold.
    for (const [id, pts] of tracks) {
      const sel = id === state.selected;
      ctx.strokeStyle = colour(id);
      ctx.globalAlpha = state.selected === null ? 0.55 : sel ? 1 : 0.12;
      ctx.lineWidth = sel ? 3 : 1.2;
      ctx.beginPath();
      let started = false;
      for (const [t, x, y] of pts) {
        if (!sel && t > state.t) break;
        if (started) ctx.lineTo(X(x), Y(y)); else { ctx.moveTo(X(x), Y(y)); started = true; }
      }
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    const frame = D.frames[state.t];
    for (const p of frame.people) {
      if (!p.ground) continue;
      const sel = p.id === state.selected;
      ctx.fillStyle = colour(p.id);
      ctx.globalAlpha = state.selected === null || sel ? 1 : 0.3;
      ctx.beginPath();
      ctx.arc(X(p.ground[0]), Y(p.ground[1]), sel ? 6 : 4, 0, 2 * Math.PI);
      ctx.fill();
      ctx.fillText(String(p.id), X(p.ground[0]), Y(p.ground[1]) - 7);
    }
    ctx.globalAlpha = 1;
    for (const c of D.cameras) {
      if (!c.centre) continue;
      ctx.fillStyle = '#1f3fbf';
      ctx.beginPath();
      ctx.arc(X(c.centre[0]), Y(c.centre[1]), 5, 0, 2 * Math.PI);
      ctx.fill();
      ctx.font = 'bold 13px sans-serif';
      ctx.fillText('C' + c.number, X(c.centre[0]), Y(c.centre[1]) - 8);
      ctx.font = '11px sans-serif';
    }
    ctx.restore();
  }

  function renderInfo() {
    const info = $('info');
    if (state.selected === null) {
      info.textContent = 'Click a box or a dot on the map to follow one identity in every view.';
      return;
    }
    const id = state.selected;
    const here = D.frames[state.t].people.find((p) => p.id === id);
    const seen = D.frames.filter((f) => f.people.some((p) => p.id === id)).map((f) => f.frame);
    let s = 'Identity ' + id + (singleView.has(id) ? ' (single-view: never seen by two cameras at once)' : '') + ': ';
    s += here ? 'in this frame in camera' + (Object.keys(here.boxes).length > 1 ? 's ' : ' ') + Object.keys(here.boxes).map((c) => 'C' + c).join(', ') : 'not in this frame';
    s += '; in ' + seen.length + ' of ' + D.frames.length + ' frames (' + seen[0] + ' to ' + seen[seen.length - 1] + ').';
    if (here && D.truth) {
      const truths = [...new Set(Object.values(here.boxes).map((b) => b.truth))];
      s += ' Annotated person' + (truths.length > 1 ? 's' : '') + ': ' + truths.map((t) => (t === null ? 'none' : t)).join(', ') + '.';
    }
    info.textContent = s;
  }

  function show(t) {
    state.t = Math.max(0, Math.min(D.frames.length - 1, t));
    const f = D.frames[state.t];
    $('slider').value = String(state.t);
    $('frame-label').textContent = 'frame ' + f.frame + ' (' + (state.t + 1) + ' of ' + D.frames.length + ')';
    renderViews();
    renderMap();
    renderInfo();
    document.body.dataset.frame = String(f.frame);
    // The address says what is shown, so a link (or a reload) opens the same view.
    const h = '#frame=' + f.frame + (state.selected === null ? '' : '&id=' + state.selected) + (state.pair ? '&pair=' + state.pair.join(',') : '') + (state.truth ? '&truth=1' : '');
    if (location.hash !== h) history.replaceState(null, '', h);
  }

  function select(id) {
    state.selected = state.selected === id ? null : id;
    document.body.dataset.selected = state.selected === null ? '' : String(state.selected);
    show(state.t);
  }

  function play(on) {
    if (state.timer) { clearInterval(state.timer); state.timer = null; }
    if (on) state.timer = setInterval(() => show((state.t + 1) % D.frames.length), 600);
    $('play').innerHTML = on ? '&#10074;&#10074; pause' : '&#9654; play';
  }

  // Controls.
  $('slider').max = String(Math.max(0, D.frames.length - 1));
  $('slider').addEventListener('input', (e) => show(Number(e.target.value)));
  $('play').addEventListener('click', () => play(!state.timer));
  $('clear').addEventListener('click', () => select(state.selected));
  const truth = $('truth');
  if (!D.truth) {
    truth.disabled = true;
    truth.parentElement.title = 'no ground truth for this run (see the notes above)';
  }
  truth.addEventListener('change', () => {
    state.truth = truth.checked;
    $('truth-legend').hidden = !state.truth;
    show(state.t);
  });
  const pair = $('pair');
  for (const [a, b] of D.pairs) {
    const o = document.createElement('option');
    o.value = a + ',' + b;
    o.textContent = 'C' + a + ' and C' + b;
    pair.appendChild(o);
  }
  pair.addEventListener('change', () => {
    state.pair = pair.value ? pair.value.split(',').map(Number) : null;
    show(state.t);
  });
  document.addEventListener('keydown', (e) => {
    const tag = e.target && e.target.tagName;
    if (tag === 'SELECT' || (tag === 'INPUT' && e.target.type === 'range')) return;
    if (e.key === 'ArrowRight') { show(state.t + 1); e.preventDefault(); }
    else if (e.key === 'ArrowLeft') { show(state.t - 1); e.preventDefault(); }
    else if (e.key === ' ' && tag !== 'BUTTON') { play(!state.timer); e.preventDefault(); }
  });
  canvas.addEventListener('click', (e) => {
    const r = canvas.getBoundingClientRect();
    const px = (e.clientX - r.left) * (canvas.width / r.width);
    const py = (e.clientY - r.top) * (canvas.height / r.height);
    let best = null;
    let bestD = 12;
    for (const p of D.frames[state.t].people) {
      if (!p.ground) continue;
      const d = Math.hypot(view.X(p.ground[0]) - px, view.Y(p.ground[1]) - py);
      if (d < bestD) { best = p.id; bestD = d; }
    }
    if (best !== null) select(best);
  });

  // For tests and for a person at the console: where a ground point is drawn,
  // in the viewport's CSS pixels, and which identity is selected.
  window.mvassocViewer = {
    mapPoint: (x, y) => {
      const r = canvas.getBoundingClientRect();
      return [r.left + view.X(x) * (r.width / canvas.width), r.top + view.Y(y) * (r.height / canvas.height)];
    },
    selected: () => state.selected,
  };

  // The header: notes and headline numbers.
  for (const n of D.notes) {
    const li = document.createElement('li');
    li.textContent = n;
    $('notes').appendChild(li);
  }
  const m = D.metrics;
  let head = D.frames.length + ' frames, ' + D.cameras.length + ' cameras, method ' + D.method;
  if (m) {
    head += ': association F1 ' + pct(m.pooled_f1) + ', IPAA-100 ' + pct(m.ipaa_100) + ', IDF1 ' + pct(m.idf1) + ', ID switches ' + (m.id_switches === null ? '-' : m.id_switches);
    if (typeof m.detector_f1 === 'number') head += ' (the detector\'s F1, IDF1\'s bound: ' + pct(m.detector_f1) + ')';
  }
  $('headline').textContent = head;
  $('subtitle').textContent = D.subtitle;
  $('map-legend').textContent = 'The ground from above: cameras (blue dots) and their fields of view (outlines), '
    + 'each identity at this frame (dots) and its track so far (lines); axes in ' + D.unit + '.';
  if (!D.frames.length) {
    $('views').textContent = 'The run has no frames.';
    return;
  }
  // Open what the address asks for: #frame=F&id=K&pair=A,B&truth=1 (on
  // load, and when a person edits the address).
  function applyHash() {
    const ask = new URLSearchParams(location.hash.slice(1));
    let start = state.t;
    if (ask.has('frame')) {
      const k = D.frames.findIndex((f) => String(f.frame) === ask.get('frame'));
      if (k >= 0) start = k;
    }
    state.selected = ask.has('id') && /^[0-9]+$/.test(ask.get('id')) ? Number(ask.get('id')) : null;
    const p = ask.get('pair');
    pair.value = p && [...pair.options].some((o) => o.value === p) ? p : '';
    state.pair = pair.value ? pair.value.split(',').map(Number) : null;
    truth.checked = ask.get('truth') === '1' && D.truth;
    state.truth = truth.checked;
    $('truth-legend').hidden = !state.truth;
    document.body.dataset.selected = state.selected === null ? '' : String(state.selected);
    show(start);
  }
  window.addEventListener('hashchange', applyHash);
  applyHash();
})();
