// The replay page: reads the cell and the runs from the JSON element, indexes each trace once
// (per-entity sorted intervals, searched by bisection), and draws the state at any instant
// without replaying from 0. Names only ever reach the DOM as text (textContent, attributes).
'use strict';
(function () {
  const DATA = JSON.parse(document.getElementById('rmc-data').textContent);
  const CELL = DATA.cell;
  const STRIDE = DATA.stride;
  const PAL = DATA.palette;
  const SVGNS = 'http://www.w3.org/2000/svg';
  // Event codes of the flat arrays (src/page/mod.rs, events_flat).
  const RELEASE = 0, DECIDE = 1, MOVE = 2, PICK = 3, PLACE = 4, PSTART = 5, PEND = 6, COMPLETE = 7, END = 8;

  const color = (ty) => PAL[ty % PAL.length];
  const wpName = (ty, k) => CELL.types[ty].name + '#' + k;
  const wpKey = (ty, k) => ty + ':' + k;
  const secs = (t) => (t / 1000).toFixed(3) + ' s';

  function svg(tag, attrs, parent) {
    const e = document.createElementNS(SVGNS, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function node(tag, cls, parent, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  // The last index i with a[i] <= t, or -1 (a sorted ascending).
  function lastLE(a, t) {
    let lo = 0, hi = a.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (a[mid] <= t) lo = mid + 1; else hi = mid;
    }
    return lo - 1;
  }
  // The first index i with a[i] >= t, or a.length.
  function firstGE(a, t) {
    let lo = 0, hi = a.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (a[mid] < t) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  // ---------------------------------------------------------------- the index of one trace
  function buildIndex(run) {
    const ev = run.events;
    const n = ev.length / STRIDE;
    const ns = CELL.stations.length;
    const times = new Float64Array(n);
    const decisions = [];
    // Machines: intervals [start, end) of processing ('processing') and of waiting for a pick
    // ('blocked'), in order of start; starved between them.
    const mach = CELL.stations.map(() => ({ start: [], end: [], phase: [], wp: [] }));
    const openProc = new Array(ns).fill(-1);
    const openBlock = new Array(ns).fill(-1);
    // Buffers: each stay [arrive, leave) of a workpiece, in order of arrival.
    const stay = CELL.stations.map(() => ({ arrive: [], leave: [], ty: [], k: [] }));
    const openStay = CELL.stations.map(() => new Map());
    const count = CELL.stations.map(() => ({ t: [], n: [] }));
    const occ = new Array(ns).fill(0);
    const completes = CELL.types.map(() => []);
    const sourcePicks = CELL.types.map(() => []);
    // Robots: one task per transfer: t0 move_start, t2 pick, t4 place; p the station it starts
    // from, a and b the link's ends.
    const tasks = CELL.robots.map(() => ({ t0: [], t2: [], t4: [], p: [], a: [], b: [], ty: [], k: [] }));
    const robotAt = CELL.robots.map((r) => r.home);
    const byWp = new Map();
    const byStation = CELL.stations.map(() => []);
    const touch = (s, i) => byStation[s].push(i);
    const wpEvent = (ty, k, i) => {
      const key = wpKey(ty, k);
      let l = byWp.get(key);
      if (!l) byWp.set(key, (l = []));
      l.push(i);
    };
    const bump = (s, t, d) => {
      occ[s] += d;
      const c = count[s];
      if (c.t.length && c.t[c.t.length - 1] === t) c.n[c.n.length - 1] = occ[s];
      else { c.t.push(t); c.n.push(occ[s]); }
    };
    for (let i = 0; i < n; i++) {
      const o = i * STRIDE, t = ev[o], code = ev[o + 1];
      const a = ev[o + 2], b = ev[o + 3], c = ev[o + 4], d = ev[o + 5], e = ev[o + 6];
      times[i] = t;
      switch (code) {
        case RELEASE: touch(c, i); wpEvent(a, b, i); bump(c, t, 1); break;
        case DECIDE: decisions.push(t); break;
        case MOVE: {
          const tk = tasks[a];
          tk.t0.push(t); tk.t2.push(Infinity); tk.t4.push(Infinity);
          tk.p.push(robotAt[a]); tk.a.push(d); tk.b.push(e); tk.ty.push(b); tk.k.push(c);
          wpEvent(b, c, i);
          break;
        }
        case PICK: {
          const tk = tasks[a];
          tk.t2[tk.t2.length - 1] = t;
          robotAt[a] = d;
          touch(d, i); wpEvent(b, c, i); bump(d, t, -1);
          const kind = CELL.stations[d].kind;
          if (kind === 'machine' && openBlock[d] >= 0) { mach[d].end[openBlock[d]] = t; openBlock[d] = -1; }
          if (kind === 'source') sourcePicks[b].push(t);
          const st = openStay[d].get(wpKey(b, c));
          if (st !== undefined) { stay[d].leave[st] = t; openStay[d].delete(wpKey(b, c)); }
          break;
        }
        case PLACE: {
          const tk = tasks[a];
          tk.t4[tk.t4.length - 1] = t;
          robotAt[a] = d;
          touch(d, i); wpEvent(b, c, i);
          if (CELL.stations[d].kind !== 'sink') bump(d, t, 1);
          if (CELL.stations[d].kind === 'buffer') {
            const s = stay[d];
            openStay[d].set(wpKey(b, c), s.arrive.length);
            s.arrive.push(t); s.leave.push(Infinity); s.ty.push(b); s.k.push(c);
          }
          break;
        }
        case PSTART: {
          const m = mach[a];
          openProc[a] = m.start.length;
          m.start.push(t); m.end.push(Infinity); m.phase.push('processing'); m.wp.push([b, c, t, d]);
          touch(a, i); wpEvent(b, c, i);
          break;
        }
        case PEND: {
          const m = mach[a];
          if (openProc[a] >= 0) { m.end[openProc[a]] = t; openProc[a] = -1; }
          openBlock[a] = m.start.length;
          m.start.push(t); m.end.push(Infinity); m.phase.push('blocked'); m.wp.push([b, c, t, t]);
          touch(a, i); wpEvent(b, c, i);
          break;
        }
        case COMPLETE: completes[a].push(t); wpEvent(a, b, i); break;
        default: break;
      }
    }
    return { run, n, times, decisions, mach, stay, count, completes, sourcePicks, tasks, byWp, byStation };
  }

  // What a robot does at t: its phase, where it is (x, y interpolated), its load.
  function robotAt(ix, r, t) {
    const tk = ix.tasks[r];
    const i = lastLE(tk.t0, t);
    const spec = CELL.robots[r];
    if (i < 0) return { phase: 'idle', at: spec.home, to: null, wp: null, from: spec.home, dest: spec.home, f: 0 };
    const t0 = tk.t0[i], t2 = tk.t2[i], t4 = tk.t4[i];
    const t1 = t2 - spec.pick, t3 = t4 - spec.place;
    const wp = [tk.ty[i], tk.k[i]];
    const p = tk.p[i], a = tk.a[i], b = tk.b[i];
    if (t >= t4) return { phase: 'idle', at: b, to: null, wp: null, from: b, dest: b, f: 0 };
    if (t < t1) return { phase: 'empty', at: p, to: a, wp, from: p, dest: a, f: t1 > t0 ? (t - t0) / (t1 - t0) : 1, loaded: false };
    if (t < t2) return { phase: 'picking', at: p, to: a, wp, from: a, dest: a, f: 0, loaded: false };
    if (t < t3) return { phase: 'loaded', at: a, to: b, wp, from: a, dest: b, f: t3 > t2 ? (t - t2) / (t3 - t2) : 1, loaded: true };
    return { phase: 'placing', at: a, to: b, wp, from: b, dest: b, f: 0, loaded: true };
  }

  function machineAt(ix, s, t) {
    const m = ix.mach[s];
    const i = lastLE(m.start, t);
    if (i < 0 || t >= m.end[i]) return { phase: 'starved', wp: null };
    const w = m.wp[i];
    return { phase: m.phase[i], wp: [w[0], w[1]], from: w[2], until: w[3] };
  }

  function bufferAt(ix, s, t) {
    const c = ix.count[s];
    const j = lastLE(c.t, t);
    const want = j < 0 ? 0 : c.n[j];
    const st = ix.stay[s];
    const out = [];
    // Stays that began by t, newest first, until every workpiece there is found.
    for (let i = lastLE(st.arrive, t); i >= 0 && out.length < want; i--) {
      if (st.leave[i] > t) out.push(i);
    }
    out.reverse();
    return out.map((i) => [st.ty[i], st.k[i]]);
  }

  const countLE = (a, t) => lastLE(a, t) + 1;

  // The state after every event at or before t, in the shape `rmc replay --state-at T --json` prints.
  function stateOf(ix, t) {
    const ids = CELL.stations.map((_, i) => i);
    const name = (s) => CELL.stations[s].name;
    const w = (x) => (x ? wpName(x[0], x[1]) : null);
    return {
      t,
      machines: ids.filter((s) => CELL.stations[s].kind === 'machine').map((s) => {
        const m = machineAt(ix, s, t);
        return { name: name(s), phase: m.phase, wp: w(m.wp) };
      }),
      buffers: ids.filter((s) => CELL.stations[s].kind === 'buffer').map((s) => ({ name: name(s), wps: bufferAt(ix, s, t).map(w) })),
      robots: CELL.robots.map((r, i) => {
        const x = robotAt(ix, i, t);
        return { name: r.name, phase: x.phase, at: name(x.at), to: x.to === null ? null : name(x.to), wp: w(x.wp) };
      }),
      parts_out: CELL.types.map((ty, i) => ({ type: ty.name, out: countLE(ix.completes[i], t), target: ty.target })),
      at_source: CELL.types.map((ty, i) => ({ type: ty.name, left: Math.max(0, ty.target - countLE(ix.sourcePicks[i], t)) })),
    };
  }

  // One event as a line of text.
  function describe(ix, i) {
    const ev = ix.run.events, o = i * STRIDE;
    const [t, code, a, b, c, d, e] = [ev[o], ev[o + 1], ev[o + 2], ev[o + 3], ev[o + 4], ev[o + 5], ev[o + 6]];
    const st = (s) => CELL.stations[s].name, ro = (r) => CELL.robots[r].name;
    let s;
    switch (code) {
      case RELEASE: s = 'release ' + wpName(a, b) + ' at ' + st(c); break;
      case DECIDE: s = ro(a) + ' decides ' + (b < 0 ? 'wait' : st(b) + ' → ' + st(c) + ' ' + CELL.types[d].name); break;
      case MOVE: s = ro(a) + ' starts ' + wpName(b, c) + ' ' + st(d) + ' → ' + st(e); break;
      case PICK: s = ro(a) + ' picks ' + wpName(b, c) + ' at ' + st(d); break;
      case PLACE: s = ro(a) + ' places ' + wpName(b, c) + ' at ' + st(d); break;
      case PSTART: s = st(a) + ' starts ' + wpName(b, c) + ' until ' + secs(d); break;
      case PEND: s = st(a) + ' finishes ' + wpName(b, c); break;
      case COMPLETE: s = wpName(a, b) + ' complete'; break;
      case END: s = 'episode end: ' + DATA.reasons[a]; break;
      default: s = 'event ' + code;
    }
    return { t, text: secs(t) + '  ' + s };
  }

  // ---------------------------------------------------------------- drawing
  const stations = CELL.stations;
  const xs = stations.map((s) => s.pos[0]), ys = stations.map((s) => s.pos[1]);
  const minX = Math.min(...xs), maxX = Math.max(...xs), minY = Math.min(...ys), maxY = Math.max(...ys);
  const spanX = Math.max(maxX - minX, 1), spanY = Math.max(maxY - minY, 1);
  const VIEW_W = 1000;
  let minGap = Infinity;
  for (let i = 0; i < stations.length; i++) {
    for (let j = i + 1; j < stations.length; j++) {
      const dx = xs[i] - xs[j], dy = ys[i] - ys[j];
      const g = Math.hypot(dx, dy);
      if (g > 0) minGap = Math.min(minGap, g);
    }
  }
  const spanMax = Math.max(spanX, spanY);
  const scale = (VIEW_W - 120) / Math.max(spanX, spanY * 1.6, 1);
  const R = Math.max(8, Math.min(30, (isFinite(minGap) ? minGap : spanMax) * scale * 0.28));
  const PAD = R * 2 + 16;
  const VIEW_H = Math.max(spanY * scale + 2 * PAD, 4 * R + 60);
  const px = (s) => PAD + (stations[s].pos[0] - minX) * scale + (VIEW_W - 2 * PAD - spanX * scale) / 2;
  const py = (s) => VIEW_H - PAD - (stations[s].pos[1] - minY) * scale;

  function drawCell(view, ix, ui) {
    const g = svg('svg', { class: 'cell', viewBox: '0 0 ' + VIEW_W + ' ' + VIEW_H.toFixed(1), role: 'img' }, view);
    const defs = svg('defs', {}, g);
    CELL.types.forEach((_, ty) => {
      const m = svg('marker', { id: 'arrow-' + ui.id + '-' + ty, viewBox: '0 0 10 10', refX: 9, refY: 5, markerWidth: 6, markerHeight: 6, orient: 'auto-start-reverse' }, defs);
      svg('path', { d: 'M0,0 L10,5 L0,10 z', fill: color(ty) }, m);
    });
    const links = svg('g', { class: 'links' }, g);
    CELL.links.forEach((l) => {
      const x1 = px(l.from), y1 = py(l.from), x2 = px(l.to), y2 = py(l.to);
      const len = Math.hypot(x2 - x1, y2 - y1) || 1;
      const ux = (x2 - x1) / len, uy = (y2 - y1) / len;
      l.types.forEach((ty, j) => {
        // Parallel strokes per type, to the right of the direction, so a→b and b→a stay apart.
        const off = 3 + 4 * j;
        const ox = -uy * off, oy = ux * off;
        const path = svg('line', {
          class: 'link', x1: (x1 + ux * R + ox).toFixed(1), y1: (y1 + uy * R + oy).toFixed(1),
          x2: (x2 - ux * (R + 2) + ox).toFixed(1), y2: (y2 - uy * (R + 2) + oy).toFixed(1),
          stroke: color(ty), 'marker-end': 'url(#arrow-' + ui.id + '-' + ty + ')',
        }, links);
        svg('title', {}, path).textContent = stations[l.from].name + ' → ' + stations[l.to].name + ' (' + CELL.types[ty].name + ')';
      });
    });
    ui.st = stations.map((s, i) => {
      const x = px(i), y = py(i);
      const grp = svg('g', { class: 'station ' + s.kind, transform: 'translate(' + x.toFixed(1) + ',' + y.toFixed(1) + ')' }, g);
      grp.dataset.station = s.name;
      grp.dataset.kind = s.kind;
      let body;
      if (s.kind === 'machine') body = svg('rect', { class: 'body', x: -R, y: -R, width: 2 * R, height: 2 * R, rx: 4 }, grp);
      else if (s.kind === 'buffer') body = svg('rect', { class: 'body', x: -R * 1.2, y: -R * 0.6, width: 2.4 * R, height: 1.2 * R, rx: 2 }, grp);
      else if (s.kind === 'source') body = svg('polygon', { class: 'body', points: [-R, -R, R, 0, -R, R].join(',') }, grp);
      else body = svg('circle', { class: 'body', r: R }, grp);
      svg('title', {}, body).textContent = s.name + ' (' + s.kind + (s.capacity !== null ? ', capacity ' + s.capacity : '') + ')';
      const label = svg('text', { y: R + 13, 'text-anchor': 'middle' }, grp);
      label.textContent = s.name;
      const item = { g: grp, kind: s.kind, phase: null };
      if (s.kind === 'machine') {
        const circ = 2 * Math.PI * (R * 0.62);
        item.circ = circ;
        item.ring = svg('circle', { class: 'ring', r: R * 0.62, 'stroke-dasharray': circ.toFixed(2) + ' ' + circ.toFixed(2), 'stroke-dashoffset': circ.toFixed(2), transform: 'rotate(-90)' }, grp);
        item.dot = wpDot(grp, 0, 0, R * 0.38, ui);
      } else if (s.kind === 'buffer') {
        const cap = Math.min(s.capacity || 0, 8);
        item.slots = [];
        for (let k = 0; k < cap; k++) {
          const sx = -R * 1.2 + (2.4 * R) * (k + 0.5) / cap;
          item.slots.push(wpDot(grp, sx, 0, Math.min(R * 0.4, (1.1 * R) / cap), ui));
        }
        item.fill = svg('text', { y: -R * 0.75, 'text-anchor': 'middle' }, grp);
      } else {
        item.count = svg('text', { y: 4, 'text-anchor': 'middle' }, grp);
      }
      grp.addEventListener('click', () => showStation(ui, i));
      return item;
    });
    ui.robots = CELL.robots.map((r, i) => {
      const grp = svg('g', { class: 'robot' }, g);
      grp.dataset.robot = r.name;
      const body = svg('circle', { class: 'body', r: Math.max(6, R * 0.42) }, grp);
      svg('title', {}, body).textContent = r.name;
      const dot = wpDot(grp, R * 0.42, -R * 0.42, Math.max(4, R * 0.28), ui);
      const label = svg('text', { x: R * 0.5, y: R * 0.75 }, grp);
      label.textContent = r.name;
      // Robots stand beside a station, fanned out over its top, so the station's own marks and
      // the other robots stay visible.
      const ang = -Math.PI / 2 + (i - (CELL.robots.length - 1) / 2) * 0.9;
      return { g: grp, dot, dx: Math.cos(ang) * R * 1.45, dy: Math.sin(ang) * R * 1.45, key: null };
    });
  }

  function wpDot(parent, x, y, r, ui) {
    const c = svg('circle', { class: 'wp', cx: x.toFixed(1), cy: y.toFixed(1), r: r.toFixed(1), visibility: 'hidden' }, parent);
    c.addEventListener('click', (e) => {
      e.stopPropagation();
      if (c.dataset.wp) followWp(ui, c.dataset.ty | 0, +c.dataset.k);
    });
    return { c, key: null };
  }

  function setDot(dot, wp, cls) {
    const key = wp ? wpKey(wp[0], wp[1]) : null;
    if (key !== dot.key) {
      dot.key = key;
      if (wp) {
        dot.c.setAttribute('fill', color(wp[0]));
        dot.c.setAttribute('visibility', 'visible');
        dot.c.dataset.wp = wpName(wp[0], wp[1]);
        dot.c.dataset.ty = wp[0];
        dot.c.dataset.k = wp[1];
      } else {
        dot.c.setAttribute('visibility', 'hidden');
        delete dot.c.dataset.wp;
      }
    }
    dot.c.classList.toggle('followed', key !== null && key === state.followed);
    dot.c.classList.toggle('in-deadlock', cls !== undefined && key !== null && cls.has(key));
  }

  // The Gantt: machines and robots on rows, the colours of `rmc simulate --gantt`; one path per
  // (style, type) so a long trace stays a few DOM nodes.
  function drawGantt(view, ix, ui, tEnd) {
    const machines = stations.map((s, i) => i).filter((i) => stations[i].kind === 'machine');
    const rows = machines.length + CELL.robots.length;
    const left = 90, rowH = 18, top = 6, W = 1000;
    const plotW = W - left - 10;
    const H = top + rowH * rows + 22;
    const wrap = node('div', 'gantt-wrap', view);
    const g = svg('svg', { viewBox: '0 0 ' + W + ' ' + H, class: 'gantt' }, wrap);
    const defs = svg('defs', {}, g);
    PAL.forEach((c, i) => {
      const p = svg('pattern', { id: 'h' + ui.id + '-' + i, width: 6, height: 6, patternUnits: 'userSpaceOnUse', patternTransform: 'rotate(45)' }, defs);
      svg('rect', { width: 6, height: 6, fill: 'white' }, p);
      svg('line', { x1: 0, y1: 0, x2: 0, y2: 6, stroke: c, 'stroke-width': 3 }, p);
    });
    const x = (t) => left + (plotW * t) / Math.max(tEnd, 1);
    const paths = new Map();
    const bar = (row, t0, t1, ty, style) => {
      if (!(t1 >= t0)) return;
      const key = style + ty;
      const y = top + rowH * row + 2;
      const w = Math.max(x(t1) - x(t0), 0.4);
      paths.set(key, (paths.get(key) || '') + 'M' + x(t0).toFixed(2) + ' ' + y + 'h' + w.toFixed(2) + 'v' + (rowH - 4) + 'h' + (-w).toFixed(2) + 'z');
    };
    machines.forEach((s, row) => {
      const m = ix.mach[s];
      for (let i = 0; i < m.start.length; i++) {
        const end = m.end[i] === Infinity ? ix.run.end : m.end[i];
        bar(row, m.start[i], end, m.wp[i][0], m.phase[i] === 'processing' ? 'solid' : 'hatch');
      }
    });
    CELL.robots.forEach((r, j) => {
      const tk = ix.tasks[j];
      const row = machines.length + j;
      for (let i = 0; i < tk.t0.length; i++) {
        const t2 = Math.min(tk.t2[i], ix.run.end), t4 = Math.min(tk.t4[i], ix.run.end);
        bar(row, tk.t0[i], t2, tk.ty[i], 'pale');
        if (tk.t2[i] !== Infinity) bar(row, t2, t4, tk.ty[i], 'solid');
      }
    });
    const labels = machines.map((s) => stations[s].name).concat(CELL.robots.map((r) => r.name));
    labels.forEach((name, i) => {
      const y = top + rowH * i;
      svg('line', { x1: left, y1: y, x2: left + plotW, y2: y, stroke: '#eee' }, g);
      svg('text', { x: 4, y: y + rowH * 0.7, 'font-size': 11 }, g).textContent = name;
    });
    for (const [key, d] of paths) {
      const style = key.replace(/[0-9]+$/, ''), ty = +key.slice(style.length);
      const attrs = { d };
      if (style === 'hatch') attrs.fill = 'url(#h' + ui.id + '-' + (ty % PAL.length) + ')';
      else attrs.fill = color(ty);
      if (style === 'pale') attrs['fill-opacity'] = 0.35;
      svg('path', attrs, g);
    }
    for (let k = 0; k <= 10; k++) {
      const t = (tEnd * k) / 10;
      svg('text', { x: x(t), y: H - 6, 'text-anchor': 'middle', 'font-size': 10 }, g).textContent = (t / 1000).toFixed(0) + ' s';
    }
    const cursor = node('div', 'cursor', wrap);
    wrap.addEventListener('click', (e) => {
      const r = wrap.getBoundingClientRect();
      const fx = ((e.clientX - r.left) / r.width) * W;
      seek(Math.round(((fx - left) / plotW) * tEnd));
    });
    ui.gantt = { wrap, cursor, frac: (t) => x(t) / W, width: 0 };
  }

  // ---------------------------------------------------------------- the page
  const runs = DATA.runs.map((run, id) => ({ id, run, ix: buildIndex(run) }));
  const tEnd = Math.max(1, ...DATA.runs.map((r) => r.end));
  const allTimes = mergeSorted(runs.map((u) => u.ix.times));
  const allDecisions = mergeSorted(runs.map((u) => u.ix.decisions));
  const state = { t: 0, playing: false, speed: 10, followed: null, last: 0, frames: [] };

  function mergeSorted(lists) {
    const all = [];
    for (const l of lists) for (let i = 0; i < l.length; i++) all.push(l[i]);
    all.sort((a, b) => a - b);
    const out = [];
    for (const t of all) if (!out.length || out[out.length - 1] !== t) out.push(t);
    return Float64Array.from(out);
  }

  document.getElementById('title').textContent = DATA.title;
  const main = document.getElementById('runs');
  for (const ui of runs) {
    const view = node('section', 'run', main);
    view.dataset.run = ui.run.label;
    ui.view = view;
    const sum = node('div', 'summary', view);
    node('strong', 'label', sum, ui.run.label);
    node('span', '', sum, 'seed ' + ui.run.seed);
    node('span', 'makespan', sum, 'makespan ' + secs(ui.run.makespan));
    const reason = node('span', 'reason ' + (ui.run.reason || 'unfinished'), sum, ui.run.reason ? ui.run.reason.replace('_', ' ') : 'no episode end');
    reason.dataset.reason = ui.run.reason || '';
    ui.dead = new Set(ui.run.deadlock.wps.map((w) => wpKey(w[0], w[1])));
    if (ui.run.reason === 'deadlock') {
      const names = ui.run.deadlock.stations.map((s) => stations[s].name);
      const wps = ui.run.deadlock.wps.map((w) => wpName(w[0], w[1]));
      node('div', 'deadlock-note', view, 'deadlock at ' + secs(ui.run.makespan) + ': ' +
        (names.length ? names.join(', ') + ' hold ' + wps.join(', ') + ', each waiting for room held by another' : 'no robot has a feasible move'));
    }
    const parts = node('div', 'parts', view);
    ui.parts = CELL.types.map((ty, i) => {
      const p = node('span', 'part', parts);
      p.dataset.type = ty.name;
      node('span', '', p, ty.name);
      const bar = node('span', 'bar', p);
      const fill = node('span', '', bar);
      fill.style.background = color(i);
      const txt = node('span', 'count', p, '');
      return { p, fill, txt, out: -1 };
    });
    drawCell(view, ui.ix, ui);
    drawGantt(view, ui.ix, ui, tEnd);
  }
  if (runs.length > 1) drawCurves();

  function drawCurves() {
    const sec = document.getElementById('compare');
    sec.hidden = false;
    const W = 1000, H = 220, left = 50, bottom = 24, top = 10;
    const g = svg('svg', { viewBox: '0 0 ' + W + ' ' + H }, document.getElementById('curves'));
    const maxOut = Math.max(1, ...CELL.types.map((t) => t.target));
    const x = (t) => left + ((W - left - 10) * t) / tEnd;
    const y = (n) => H - bottom - ((H - bottom - top) * n) / maxOut;
    runs.forEach((ui, r) => {
      CELL.types.forEach((ty, i) => {
        const c = ui.ix.completes[i];
        let d = 'M' + x(0) + ' ' + y(0);
        for (let j = 0; j < c.length; j++) d += 'H' + x(c[j]).toFixed(1) + 'V' + y(j + 1).toFixed(1);
        d += 'H' + x(ui.run.end).toFixed(1);
        svg('path', { d, fill: 'none', stroke: color(i), 'stroke-width': 1.6, 'stroke-dasharray': r ? '6 3' : 'none' }, g);
      });
      const lg = svg('text', { x: left + 8, y: top + 14 + 14 * r, 'font-size': 12 }, g);
      lg.textContent = (r ? '- - ' : '—— ') + ui.run.label + ': makespan ' + secs(ui.run.makespan) + ', ' + (ui.run.reason || 'unfinished');
    });
    svg('line', { x1: left, y1: y(0), x2: W - 10, y2: y(0), stroke: '#999' }, g);
    svg('text', { x: 4, y: y(maxOut) + 4, 'font-size': 10 }, g).textContent = String(maxOut);
    svg('text', { x: 4, y: y(0), 'font-size': 10 }, g).textContent = '0';
    state.curveCursor = svg('line', { x1: x(0), y1: top, x2: x(0), y2: H - bottom, stroke: '#c00', 'stroke-width': 1.5 }, g);
    state.curveX = x;
  }

  // ---------------------------------------------------------------- render at an instant
  function render() {
    const t = state.t;
    clock.textContent = secs(t);
    slider.value = String(Math.round(t));
    for (const ui of runs) renderRun(ui, t);
    if (state.curveCursor) {
      const cx = state.curveX(t).toFixed(1);
      state.curveCursor.setAttribute('x1', cx);
      state.curveCursor.setAttribute('x2', cx);
    }
    markCurrent();
  }

  function renderRun(ui, t) {
    const ix = ui.ix;
    const ended = t >= ui.run.end && ui.run.reason === 'deadlock';
    const deadSt = ended ? new Set(ui.run.deadlock.stations) : null;
    const dead = ended ? ui.dead : undefined;
    ui.st.forEach((it, s) => {
      let phase = it.kind;
      if (it.kind === 'machine') {
        const m = machineAt(ix, s, t);
        phase = m.phase;
        setDot(it.dot, m.wp, dead);
        const f = m.phase === 'processing' && m.until > m.from ? Math.min(1, (t - m.from) / (m.until - m.from)) : m.phase === 'blocked' ? 1 : 0;
        it.ring.setAttribute('stroke-dashoffset', (it.circ * (1 - f)).toFixed(2));
        it.ring.setAttribute('visibility', m.phase === 'processing' ? 'visible' : 'hidden');
      } else if (it.kind === 'buffer') {
        const content = bufferAt(ix, s, t);
        it.slots.forEach((d, k) => setDot(d, content[k] || null, dead));
        const fill = content.length + '/' + stations[s].capacity;
        if (it.fillText !== fill) { it.fill.textContent = fill; it.fillText = fill; }
        it.g.dataset.fill = String(content.length);
      } else if (it.kind === 'source') {
        let left = 0;
        CELL.types.forEach((ty, i) => { if (ty.source === s) left += Math.max(0, ty.target - countLE(ix.sourcePicks[i], t)); });
        if (it.text !== left) { it.count.textContent = String(left); it.text = left; }
        it.g.dataset.left = String(left);
      } else {
        let out = 0;
        CELL.types.forEach((ty, i) => { if (ty.sink === s) out += countLE(ix.completes[i], t); });
        if (it.text !== out) { it.count.textContent = String(out); it.text = out; }
      }
      if (it.phase !== phase) { it.g.dataset.phase = phase; it.phase = phase; }
      it.g.classList.toggle('in-deadlock', deadSt !== null && deadSt.has(s));
      it.g.classList.toggle('on-route', state.route !== undefined && state.route.has(s));
    });
    ui.robots.forEach((it, r) => {
      const x = robotAt(ix, r, t);
      const fx = px(x.from) + (px(x.dest) - px(x.from)) * x.f;
      const fy = py(x.from) + (py(x.dest) - py(x.from)) * x.f;
      it.g.setAttribute('transform', 'translate(' + (fx + it.dx).toFixed(1) + ',' + (fy + it.dy).toFixed(1) + ')');
      if (it.g.dataset.phase !== x.phase) it.g.dataset.phase = x.phase;
      setDot(it.dot, x.loaded ? x.wp : null, dead);
    });
    ui.parts.forEach((p, i) => {
      const out = countLE(ix.completes[i], t);
      if (out !== p.out) {
        p.out = out;
        const target = CELL.types[i].target;
        p.txt.textContent = out + ' / ' + target;
        p.p.dataset.out = String(out);
        p.fill.style.width = (100 * Math.min(1, out / Math.max(1, target))).toFixed(1) + '%';
      }
    });
    // The width is read on load and on resize only: reading it here would force a layout per frame.
    ui.gantt.cursor.style.transform = 'translateX(' + (ui.gantt.frac(t) * ui.gantt.width).toFixed(1) + 'px)';
  }

  // ---------------------------------------------------------------- details: a station, a workpiece
  const detailsTitle = document.getElementById('details-title');
  const detailsList = document.getElementById('details-list');
  const MAX_ROWS = 400;
  function listEvents(ui, title, idxs) {
    detailsTitle.textContent = title;
    detailsList.textContent = '';
    // Around the current instant when the history is long.
    let from = 0;
    if (idxs.length > MAX_ROWS) {
      const times = idxs.map((i) => ui.ix.times[i]);
      from = Math.max(0, Math.min(idxs.length - MAX_ROWS, lastLE(times, state.t) - MAX_ROWS / 2));
      node('li', 'more', detailsList, '… ' + from + ' earlier, ' + Math.max(0, idxs.length - from - MAX_ROWS) + ' later');
    }
    state.rows = [];
    for (const i of idxs.slice(from, from + MAX_ROWS)) {
      const d = describe(ui.ix, i);
      const li = node('li', '', detailsList, (runs.length > 1 ? ui.run.label + ': ' : '') + d.text);
      li.dataset.t = String(d.t);
      li.addEventListener('click', () => seek(d.t));
      state.rows.push(li);
    }
    markCurrent();
  }
  function markCurrent() {
    if (!state.rows) return;
    let cur = null;
    for (const li of state.rows) if (+li.dataset.t <= state.t) cur = li;
    for (const li of state.rows) li.classList.toggle('current', li === cur);
  }
  function showStation(ui, s) {
    state.followed = null;
    state.route = undefined;
    listEvents(ui, 'station ' + stations[s].name + ' (' + stations[s].kind + ')', ui.ix.byStation[s]);
    render();
  }
  function followWp(ui, ty, k) {
    const key = wpKey(ty, k);
    state.followed = key;
    const idxs = ui.ix.byWp.get(key) || [];
    const ev = ui.ix.run.events;
    const route = new Set([CELL.types[ty].source]);
    for (const i of idxs) {
      const o = i * STRIDE, code = ev[o + 1];
      if (code === PLACE || code === PICK) route.add(ev[o + 5]);
      if (code === MOVE) { route.add(ev[o + 5]); route.add(ev[o + 6]); }
    }
    state.route = route;
    listEvents(ui, 'workpiece ' + wpName(ty, k), idxs);
    render();
  }

  // ---------------------------------------------------------------- controls
  const clock = document.getElementById('clock');
  const slider = document.getElementById('slider');
  const playBtn = document.getElementById('play');
  const speedSel = document.getElementById('speed');
  slider.max = String(tEnd);

  function seek(t) {
    state.t = Math.max(0, Math.min(tEnd, t));
    render();
  }
  function play() {
    if (state.playing) return;
    if (state.t >= tEnd) state.t = 0;
    state.playing = true;
    playBtn.textContent = 'pause';
    state.last = performance.now();
    requestAnimationFrame(frame);
  }
  function pause() {
    state.playing = false;
    playBtn.textContent = 'play';
  }
  function frame(now) {
    if (!state.playing) return;
    const start = performance.now();
    state.t = Math.min(tEnd, state.t + (now - state.last) * state.speed);
    state.last = now;
    render();
    state.frames.push(performance.now() - start);
    if (state.frames.length > 10000) state.frames.shift();
    if (state.t >= tEnd) pause();
    else requestAnimationFrame(frame);
  }
  function step(list, dir) {
    const t = state.t;
    if (dir > 0) {
      const i = lastLE(list, t) + 1;
      if (i < list.length) seek(list[i]);
    } else {
      const i = firstGE(list, t) - 1;
      if (i >= 0) seek(list[i]);
    }
  }
  function setSpeed(v) {
    state.speed = v;
    speedSel.value = String(v);
  }
  playBtn.addEventListener('click', () => (state.playing ? pause() : play()));
  slider.addEventListener('input', () => seek(+slider.value));
  speedSel.addEventListener('change', () => setSpeed(+speedSel.value));
  document.getElementById('next-event').addEventListener('click', () => step(allTimes, 1));
  document.getElementById('prev-event').addEventListener('click', () => step(allTimes, -1));
  document.getElementById('next-decision').addEventListener('click', () => step(allDecisions, 1));
  document.getElementById('prev-decision').addEventListener('click', () => step(allDecisions, -1));
  const speeds = Array.from(speedSel.options).map((o) => +o.value);
  document.addEventListener('keydown', (e) => {
    if (e.target === slider && (e.key === 'ArrowLeft' || e.key === 'ArrowRight')) e.preventDefault();
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const list = e.shiftKey ? allDecisions : allTimes;
    switch (e.key) {
      case ' ': e.preventDefault(); state.playing ? pause() : play(); break;
      case 'ArrowRight': e.preventDefault(); step(list, 1); break;
      case 'ArrowLeft': e.preventDefault(); step(list, -1); break;
      case 'Home': e.preventDefault(); seek(0); break;
      case 'End': e.preventDefault(); seek(tEnd); break;
      case '+': case '=': setSpeed(speeds[Math.min(speeds.length - 1, speeds.indexOf(state.speed) + 1)]); break;
      case '-': setSpeed(speeds[Math.max(0, speeds.indexOf(state.speed) - 1)]); break;
      default: break;
    }
  });
  function measure() {
    for (const ui of runs) ui.gantt.width = ui.gantt.wrap.clientWidth;
  }
  window.addEventListener('resize', () => { measure(); render(); });
  measure();
  setSpeed(10);

  // For tests and scripts: the same reconstruction the page draws from.
  window.rmc = {
    seek, play, pause, setSpeed,
    time: () => state.t,
    end: tEnd,
    state: (r, t) => stateOf(runs[r].ix, t),
    frames: () => state.frames.slice(),
    events: () => runs.map((u) => u.ix.n),
  };
  render();
  document.body.dataset.ready = '1';
})();
