// headloc-monitor setup page (docs/commissioning.md, "Setup page"). Plain JavaScript, no library.
//
// Data, all from the monitor serving this page:
//   geometry.json  camera K, the hazard's floor frame (origin, x, y, n in the left rectified
//                  frame), the hazard, the file's zones and the running ones, ISO 13855's S
//   live.json      the monitor's state and people (their points in the left rectified frame)
//   map.json       the learned background as floor cells with their height (cm)
//   coverage.json  what the cameras see: per floor cell and body-part height, seen / out of view
//                  / hidden / unknown (coverage.h coverage_json: the running config's map, as
//                  --print-coverage computes it), and the start-up check's limit
//   frame.jpg      the newest left rectified image
// Floor coordinates are the hazard's floor frame (headloc/monitor/zones.h): x = the camera's right
// on the floor, y = away from the camera, origin = the hazard's floor point; metres.
// Writes (POST zones, hazard) carry "Authorization: Bearer <write token>"; the token comes from
// the address's fragment (#token=..., never sent to a server) or the field on the page.
'use strict';

(() => {
  const $ = (id) => document.getElementById(id);
  const COLOURS = {warning: '#f5c400', slow: '#ff8a00', stop: '#ff2020'};
  const STRICTNESS = {warning: 0, slow: 1, stop: 2};
  const PERSON = '#00e5ff';
  const HIT_PX = 8;      // how near (canvas px) a zone's edge must be to grab it
  const SNAP_M = 0.01;   // drags move by whole centimetres
  const MIN_SIZE_M = 0.05;

  // The coverage layer's tints (RGB) by cell code (coverage.h view_code); seen cells untinted.
  const COVERAGE_TINT = {o: [40, 80, 255], n: [40, 80, 255], l: [200, 50, 255], r: [200, 50, 255],
                         u: [150, 150, 150]};
  const COVERAGE_ALPHA = 0.75;

  const S = {
    geometry: null, zones: [], live: null, map: null, mapCanvas: null, image: null,
    coverage: null, coverageCanvases: [], coverageHeight: -1, coverageError: '',
    serverCoverage: null,
    view: null, drag: null, hover: null, token: '', picking: false, pendingHazard: null,
    validation: '', ready: false,
    drawn: {image: false, gridLines: 0, imageZones: 0, imagePeople: 0, mapZones: 0,
            mapPeople: 0, mapCells: 0, separation: false, coverageCells: 0},
  };

  // ---- vectors and the floor frame ----
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const mul = (a, k) => [a[0] * k, a[1] * k, a[2] * k];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const round3 = (v) => Math.round(v * 1000) / 1000;
  const snap = (v) => Math.round(v / SNAP_M) * SNAP_M;
  const clone = (v) => JSON.parse(JSON.stringify(v));

  function floorToLeft(x, y) {
    const f = S.geometry.frame;
    return add(f.origin, add(mul(f.x, x), mul(f.y, y)));
  }
  function leftToFloor(p) {
    const f = S.geometry.frame;
    const d = sub(p, f.origin);
    return [dot(d, f.x), dot(d, f.y)];
  }
  function onFloor(p) {  // p's projection onto the floor plane
    const fp = S.geometry.floor_plane, n = [fp[0], fp[1], fp[2]];
    return sub(p, mul(n, dot(n, p) + fp[3]));
  }
  function project(p) {  // left rectified frame -> image pixel, or null behind the camera
    if (p[2] < 0.1) return null;
    const [fx, fy, cx, cy] = S.geometry.K;
    return [fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy];
  }

  // ---- zones ----
  function zoneOutline(z, step) {  // floor points along the zone's edge
    const pts = [];
    if (z.box) {
      const [x0, x1] = z.box.x, [y0, y1] = z.box.y;
      const corners = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]];
      for (let i = 0; i < 4; ++i) {
        const [a, b] = [corners[i], corners[i + 1]];
        const n = Math.max(2, Math.ceil(Math.hypot(b[0] - a[0], b[1] - a[1]) / step));
        for (let k = 0; k < n; ++k)
          pts.push([a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n]);
      }
      pts.push(corners[4]);
    } else {
      const n = Math.max(24, Math.ceil(2 * Math.PI * z.distance_m / step));
      for (let k = 0; k <= n; ++k) {
        const a = 2 * Math.PI * k / n;
        pts.push([z.distance_m * Math.cos(a), z.distance_m * Math.sin(a)]);
      }
    }
    return pts;
  }
  // The smallest floor distance from the hazard to the zone's edge (zones.h zone_reach_m).
  function reach(z) {
    if (!z.box) return z.distance_m;
    const [x0, x1] = z.box.x, [y0, y1] = z.box.y;
    if (x0 > 0 || x1 < 0 || y0 > 0 || y1 < 0) return 0;
    return Math.min(-x0, x1, -y0, y1);
  }
  const byStrictness = (a, b) => STRICTNESS[a.kind] - STRICTNESS[b.kind];

  // ---- the image view ----
  function strokeFloorPath(ctx, floorPts) {  // draws the visible runs; true if any was drawn
    let drawn = false, open = false;
    ctx.beginPath();
    for (const [x, y] of floorPts) {
      const px = project(floorToLeft(x, y));
      if (!px) { open = false; continue; }
      if (open) { ctx.lineTo(px[0], px[1]); drawn = true; } else ctx.moveTo(px[0], px[1]);
      open = true;
    }
    ctx.stroke();
    return drawn;
  }

  function drawImage() {
    const c = $('image'), ctx = c.getContext('2d');
    const g = S.geometry;
    if (!g) return;
    if (c.width !== g.image.width) { c.width = g.image.width; c.height = g.image.height; }
    ctx.fillStyle = '#000';
    ctx.fillRect(0, 0, c.width, c.height);
    S.drawn.image = false;
    if (S.image) { ctx.drawImage(S.image, 0, 0, c.width, c.height); S.drawn.image = true; }
    S.drawn.gridLines = 0;
    if ($('grid').checked) {
      ctx.lineWidth = 1;
      for (let k = -16; k <= 16; ++k) {
        ctx.strokeStyle = k === 0 ? 'rgba(255,255,255,0.75)' : 'rgba(255,255,255,0.3)';
        const along = [], across = [];
        for (let t = -8; t <= 8.001; t += 0.1) { along.push([k * 0.5, t]); across.push([t, k * 0.5]); }
        if (strokeFloorPath(ctx, along)) ++S.drawn.gridLines;
        if (strokeFloorPath(ctx, across)) ++S.drawn.gridLines;
      }
    }
    S.drawn.imageZones = 0;
    ctx.lineWidth = 3;
    for (const z of S.zones) {
      ctx.strokeStyle = COLOURS[z.kind];
      if (strokeFloorPath(ctx, zoneOutline(z, 0.05))) ++S.drawn.imageZones;
      const label = project(floorToLeft(...(z.box ? [z.box.x[1], z.box.y[0]] : [z.distance_m, 0])));
      if (label) {
        ctx.fillStyle = COLOURS[z.kind];
        ctx.font = '14px sans-serif';
        ctx.fillText(z.name, label[0] + 4, label[1] - 4);
      }
    }
    // The hazard: a magenta cross joined to its floor point.
    const h = project(g.hazard_left), hf = project(onFloor(g.hazard_left));
    ctx.strokeStyle = '#ff00ff';
    ctx.lineWidth = 2;
    if (h) {
      ctx.beginPath();
      ctx.moveTo(h[0] - 8, h[1]); ctx.lineTo(h[0] + 8, h[1]);
      ctx.moveTo(h[0], h[1] - 8); ctx.lineTo(h[0], h[1] + 8);
      if (hf) { ctx.moveTo(h[0], h[1]); ctx.lineTo(hf[0], hf[1]); }
      ctx.stroke();
    }
    if (S.pendingHazard) {
      const p = project(S.pendingHazard.hazard_left);
      if (p) {
        ctx.strokeStyle = '#ffffff';
        ctx.beginPath();
        ctx.arc(p[0], p[1], 9, 0, 2 * Math.PI);
        ctx.stroke();
      }
    }
    S.drawn.imagePeople = 0;
    for (const person of (S.live ? S.live.people : [])) {
      const head = project(person.p_left), foot = project(onFloor(person.p_left));
      ctx.strokeStyle = PERSON;
      ctx.lineWidth = 2;
      if (foot) {
        ctx.beginPath();
        ctx.arc(foot[0], foot[1], 10, 0, 2 * Math.PI);
        if (head) { ctx.moveTo(foot[0], foot[1]); ctx.lineTo(head[0], head[1]); }
        ctx.stroke();
        ctx.fillStyle = PERSON;
        ctx.font = '14px sans-serif';
        ctx.fillText(personLabel(person), foot[0] + 12, foot[1] + 5);
        ++S.drawn.imagePeople;
      }
    }
  }

  function personLabel(p) {
    return (p.from_head ? '#' + p.id : 'body') + ' ' + p.distance_m.toFixed(2) + ' m';
  }

  // ---- the bird's-eye map ----
  function heightColour(cm) {  // rgb of a height above the floor, cm
    if (cm === null) return [0, 0, 0];
    const h = cm / 100;
    if (h < 0.1) return [70, 80, 95];
    const stops = [[0.1, [90, 140, 60]], [0.3, [120, 160, 60]], [1.0, [220, 190, 40]],
                   [2.0, [220, 60, 40]], [3.0, [160, 30, 80]]];
    for (let i = 1; i < stops.length; ++i)
      if (h <= stops[i][0]) {
        const t = (h - stops[i - 1][0]) / (stops[i][0] - stops[i - 1][0]);
        return stops[i][1].map((v, k) => Math.round(stops[i - 1][1][k] + (v - stops[i - 1][1][k]) * t));
      }
    return stops[stops.length - 1][1];
  }

  function buildMapCanvas() {  // the height map as a picture, one pixel per cell, far side up
    S.mapCanvas = null;
    const m = S.map;
    if (!m || !m.available) return;
    const c = document.createElement('canvas');
    c.width = m.cols;
    c.height = m.rows;
    const ctx = c.getContext('2d'), img = ctx.createImageData(m.cols, m.rows);
    let cells = 0;
    for (let r = 0; r < m.rows; ++r)
      for (let col = 0; col < m.cols; ++col) {
        const cm = m.height_cm[r * m.cols + col];
        const [R, G, B] = heightColour(cm);
        const i = 4 * ((m.rows - 1 - r) * m.cols + col);
        img.data[i] = R; img.data[i + 1] = G; img.data[i + 2] = B;
        img.data[i + 3] = cm === null ? 0 : 255;
        if (cm !== null) ++cells;
      }
    ctx.putImageData(img, 0, 0);
    S.mapCanvas = c;
    S.drawn.mapCells = cells;
  }

  // ---- the coverage map ----
  // coverage.json checked before use: a malformed one is shown as unavailable, never drawn.
  function checkCoverage(c) {
    if (!c || typeof c !== 'object') return 'not an object';
    if (!c.available) return c.reason || 'not available';
    const ints = ['cols', 'rows', 'col0', 'row0'];
    for (const k of ints) if (!Number.isInteger(c[k])) return k + ' is not an integer';
    for (const k of ['cell_m', 'x0_m', 'y0_m']) if (!Number.isFinite(c[k])) return k + ' is not a number';
    if (!(c.cell_m > 0) || c.cols < 1 || c.rows < 1 || c.cols * c.rows > 4e6) return 'bad grid size';
    if (!Array.isArray(c.heights_m) || !Array.isArray(c.views) || c.views.length !== c.heights_m.length ||
        c.heights_m.length < 1)
      return 'views do not match heights_m';
    for (const rows of c.views) {
      if (!Array.isArray(rows) || rows.length !== c.rows) return 'a view has the wrong number of rows';
      for (const line of rows)
        if (typeof line !== 'string' || line.length !== c.cols || !/^[sonlru]*$/.test(line))
          return 'a row is not ' + c.cols + ' cell codes';
    }
    const chk = c.check;
    if (!chk || !Number.isFinite(chk.height_m) || !Number.isFinite(chk.max_uncovered_stop_share))
      return 'no check';
    return '';
  }

  function buildCoverageCanvases() {  // one pixel per cell, far side up, per height
    S.coverageCanvases = [];
    const c = S.coverage;
    if (!c || !c.available) return;
    for (const rows of c.views) {
      const cv = document.createElement('canvas');
      cv.width = c.cols;
      cv.height = c.rows;
      const ctx = cv.getContext('2d'), img = ctx.createImageData(c.cols, c.rows);
      for (let r = 0; r < c.rows; ++r)
        for (let col = 0; col < c.cols; ++col) {
          const tint = COVERAGE_TINT[rows[r][col]];
          if (!tint) continue;
          const i = 4 * ((c.rows - 1 - r) * c.cols + col);
          img.data[i] = tint[0]; img.data[i + 1] = tint[1]; img.data[i + 2] = tint[2];
          img.data[i + 3] = Math.round(255 * COVERAGE_ALPHA);
        }
      ctx.putImageData(img, 0, 0);
      S.coverageCanvases.push(cv);
    }
  }

  // A zone's cells and how many are not seen at height index h, by the start-up check's rule
  // (coverage.h zone_coverage): a cell is the zone's when its centre is inside (zones.h
  // zone_contains), the centre computed as CoverageMap::cell_center does, to the last bit. Cells
  // of the zone beyond the map count as not seen (beyond > 0: the server's check has the exact
  // figure).
  function zoneCoverage(z, h) {
    const c = S.coverage;
    if (!c || !c.available || h < 0) return null;
    const rows = c.views[h], cell = c.cell_m;
    const rx = c.x0_m - c.col0 * cell, ry = c.y0_m - c.row0 * cell;
    const [x0, x1] = z.box ? z.box.x : [-z.distance_m, z.distance_m];
    const [y0, y1] = z.box ? z.box.y : [-z.distance_m, z.distance_m];
    const inside = z.box
      ? (x, y) => !(x < x0 || x > x1 || y < y0 || y > y1)
      : (x, y) => !(Math.hypot(x, y) > z.distance_m);
    const n = {name: z.name, kind: z.kind, cells: 0, unseen: 0, out: 0, hidden: 0, beyond: 0};
    for (let l = Math.floor(y0 / cell) - 1; l <= Math.ceil(y1 / cell) + 1; ++l)
      for (let k = Math.floor(x0 / cell) - 1; k <= Math.ceil(x1 / cell) + 1; ++k) {
        const x = (k + 0.5) * cell + rx, y = (l + 0.5) * cell + ry;
        if (!inside(x, y)) continue;
        ++n.cells;
        const col = k - c.col0, r = l - c.row0;
        if (col < 0 || col >= c.cols || r < 0 || r >= c.rows) { ++n.unseen; ++n.beyond; continue; }
        const v = rows[r][col];
        if (v === 's') continue;
        ++n.unseen;
        if (v === 'o' || v === 'n') ++n.out; else ++n.hidden;
      }
    n.share = n.cells ? n.unseen / n.cells : 0;
    n.outShare = n.cells ? n.out / n.cells : 0;
    n.hiddenShare = n.cells ? (n.unseen - n.out) / n.cells : 0;
    return n;
  }
  const checkHeightIndex = () => {
    const c = S.coverage;
    return c && c.available ? c.heights_m.findIndex((h) => Math.abs(h - c.check.height_m) < 1e-3) : -1;
  };
  const pct = (v, d) => (100 * v).toFixed(d) + '%';

  function showCoverage() {
    const el = $('coverage'), c = S.coverage;
    if (!c || !c.available) {
      el.textContent = 'no coverage map: ' + (S.coverageError || (c && c.reason) || 'not loaded');
      el.className = 'bad';
      return;
    }
    const h = checkHeightIndex(), limit = c.check.max_uncovered_stop_share;
    const lines = ['at ' + c.check.height_m.toFixed(1) + ' m above the floor (the start-up check), ' +
                   'limit ' + pct(limit, 0) + ' of a stop zone' +
                   (c.occlusion_checked ? '' : '\n' + c.note)];
    let ok = true;
    for (const z of [...S.zones].sort(byStrictness).reverse()) {
      if (z.kind !== 'stop') continue;
      const n = zoneCoverage(z, h);
      if (!n) continue;
      const over = n.share > limit;
      ok = ok && !over;
      lines.push('stop zone "' + z.name + '": ' + pct(n.share, 1) + ' not seen (' + pct(n.outShare, 1) +
                 ' out of view, ' + pct(n.hiddenShare, 1) + ' hidden): ' +
                 (over ? 'REFUSED (> ' + pct(limit, 0) + ')' + (c.check.warn_only
                   ? ': runs only because coverage.warn_only is set; a person there is NOT seen'
                   : ': the monitor refuses to start with it')
                       : 'OK (<= ' + pct(limit, 0) + ')') +
                 (n.beyond ? '\n  (' + n.beyond + ' of its cells beyond the map, counted as not seen: ' +
                             'the server\'s check below has the exact figure)' : ''));
    }
    if (JSON.stringify(S.geometry.hazard_left) !== JSON.stringify(c.hazard_left))
      lines.push('the hazard in the file moved since the start: the map is around the running ' +
                 'hazard; the server\'s check below is for the file\'s');
    el.textContent = lines.join('\n');
    el.className = ok ? 'ok' : 'bad';
  }

  // The map's view: what is shown (the background, the zones, the camera, the hazard) with a
  // margin, one scale for both axes, y up. Fixed while a zone is dragged.
  function fitView() {
    const c = $('map');
    let x0 = -1, x1 = 1, y0 = -1, y1 = 1;
    const grow = (x, y) => { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); };
    for (const z of S.zones) {
      if (z.box) { grow(z.box.x[0], z.box.y[0]); grow(z.box.x[1], z.box.y[1]); }
      else { grow(-z.distance_m, -z.distance_m); grow(z.distance_m, z.distance_m); }
    }
    if (S.geometry) grow(S.geometry.camera_xy[0], S.geometry.camera_xy[1]);
    const m = S.map;
    if (m && m.available) {  // the background, but not much beyond the zones
      grow(Math.max(m.x_min_m, x0 - 2), Math.max(m.y_min_m, y0 - 2));
      grow(Math.min(m.x_min_m + m.cols * m.cell_m, x1 + 2), Math.min(m.y_min_m + m.rows * m.cell_m, y1 + 2));
    }
    x0 -= 0.5; x1 += 0.5; y0 -= 0.5; y1 += 0.5;
    const s = Math.min(c.width / (x1 - x0), c.height / (y1 - y0));
    S.view = {s, ox: c.width / 2 - s * (x0 + x1) / 2, oy: c.height / 2 + s * (y0 + y1) / 2};
  }
  const toMap = (x, y) => [S.view.ox + S.view.s * x, S.view.oy - S.view.s * y];
  const fromMap = (u, v) => [(u - S.view.ox) / S.view.s, (S.view.oy - v) / S.view.s];

  function drawMap() {
    const c = $('map'), ctx = c.getContext('2d');
    ctx.fillStyle = '#101010';
    ctx.fillRect(0, 0, c.width, c.height);
    if (!S.geometry || !S.view) return;
    const m = S.map, s = S.view.s;
    if (S.mapCanvas) {
      ctx.imageSmoothingEnabled = false;
      const [u, v] = toMap(m.x_min_m, m.y_min_m + m.rows * m.cell_m);
      ctx.drawImage(S.mapCanvas, u, v, m.cols * m.cell_m * s, m.rows * m.cell_m * s);
    } else {
      ctx.fillStyle = '#888';
      ctx.font = '14px sans-serif';
      ctx.fillText(m && m.reason ? m.reason : 'no background map', 10, 20);
    }
    // The coverage layer at the selected height: unseen cells tinted.
    S.drawn.coverageCells = 0;
    const cov = S.coverage, cc = S.coverageCanvases[S.coverageHeight];
    if (cc) {
      ctx.imageSmoothingEnabled = false;
      const [u, v] = toMap(cov.x0_m, cov.y0_m + cov.rows * cov.cell_m);
      ctx.drawImage(cc, u, v, cov.cols * cov.cell_m * s, cov.rows * cov.cell_m * s);
      for (const line of cov.views[S.coverageHeight])
        for (const ch of line) if (ch !== 's') ++S.drawn.coverageCells;
    }
    // 1 m grid through the hazard.
    ctx.lineWidth = 1;
    ctx.strokeStyle = 'rgba(255,255,255,0.15)';
    ctx.beginPath();
    const [wx0, wy1] = fromMap(0, 0), [wx1, wy0] = fromMap(c.width, c.height);
    for (let x = Math.ceil(wx0); x <= wx1; ++x) { const [u] = toMap(x, 0); ctx.moveTo(u, 0); ctx.lineTo(u, c.height); }
    for (let y = Math.ceil(wy0); y <= wy1; ++y) { const [, v] = toMap(0, y); ctx.moveTo(0, v); ctx.lineTo(c.width, v); }
    ctx.stroke();
    // The camera's foot.
    const [cu, cv] = toMap(...S.geometry.camera_xy);
    ctx.fillStyle = '#ddd';
    ctx.beginPath();
    ctx.moveTo(cu, cv - 9); ctx.lineTo(cu - 8, cv + 7); ctx.lineTo(cu + 8, cv + 7); ctx.closePath();
    ctx.fill();
    ctx.font = '12px sans-serif';
    ctx.fillText('camera', cu + 10, cv + 4);
    // The zones as they run now, where the page's differ (dashed grey).
    if (JSON.stringify(S.geometry.running_zones) !== JSON.stringify(S.zones)) {
      ctx.setLineDash([4, 4]);
      ctx.strokeStyle = 'rgba(200,200,200,0.6)';
      ctx.lineWidth = 1;
      for (const z of S.geometry.running_zones) {
        mapZonePath(ctx, z);
        ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    // ISO 13855's S around the hazard: the stop zone must reach at least this far.
    const iso = S.geometry.iso13855;
    ctx.setLineDash([6, 5]);
    ctx.strokeStyle = '#ff00ff';
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.arc(...toMap(0, 0), iso.s_m * s, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.setLineDash([]);
    // Dynamic separation (the config's separation section): S_p of the nearest person, the
    // distance at which the monitor stops now (plus person_margin_m), as a dashed cyan circle.
    const sep = S.live && S.live.separation;
    S.drawn.separation = !!sep;
    if (sep) {
      ctx.setLineDash([3, 4]);
      ctx.strokeStyle = PERSON;
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.arc(...toMap(0, 0), (sep.s_p + sep.person_margin_m) * s, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = PERSON;
      ctx.font = '12px sans-serif';
      const [su, sv] = toMap((sep.s_p + sep.person_margin_m) * Math.SQRT1_2, -(sep.s_p + sep.person_margin_m) * Math.SQRT1_2);
      ctx.fillText('S_p ' + sep.s_p.toFixed(2) + ' m (robot ' + sep.v_r.toFixed(2) + ' m/s)', su + 4, sv + 12);
    }
    // The zones, least strict first.
    S.drawn.mapZones = 0;
    for (const z of [...S.zones].sort(byStrictness)) {
      const active = (S.drag && S.drag.zone === z) || (S.hover && S.hover.zone === z);
      mapZonePath(ctx, z);
      ctx.fillStyle = COLOURS[z.kind] + '22';
      ctx.fill();
      ctx.strokeStyle = COLOURS[z.kind];
      ctx.lineWidth = active ? 4 : 2.5;
      ctx.stroke();
      ctx.fillStyle = COLOURS[z.kind];
      ctx.font = '13px sans-serif';
      const [lu, lv] = z.box ? toMap(z.box.x[0], z.box.y[1]) : toMap(0, z.distance_m);
      ctx.fillText(z.name, lu + 4, lv + (z.box ? 14 : -4));
      ++S.drawn.mapZones;
    }
    // The hazard.
    const [hu, hv] = toMap(0, 0);
    ctx.strokeStyle = '#ff00ff';
    ctx.lineWidth = 2.5;
    ctx.beginPath();
    ctx.moveTo(hu - 8, hv - 8); ctx.lineTo(hu + 8, hv + 8);
    ctx.moveTo(hu + 8, hv - 8); ctx.lineTo(hu - 8, hv + 8);
    ctx.stroke();
    if (S.pendingHazard) {
      const [pu, pv] = toMap(...leftToFloor(S.pendingHazard.floor_left));
      ctx.strokeStyle = '#fff';
      ctx.beginPath();
      ctx.arc(pu, pv, 9, 0, 2 * Math.PI);
      ctx.stroke();
    }
    // People: the footprint's cells, the point the monitor measured, the distance.
    S.drawn.mapPeople = 0;
    for (const p of (S.live ? S.live.people : [])) {
      ctx.fillStyle = 'rgba(0,229,255,0.35)';
      for (const cell of p.footprint_left) {
        const [fu, fv] = toMap(...leftToFloor(cell));
        ctx.fillRect(fu - 2, fv - 2, 4, 4);
      }
      const [pu, pv] = toMap(...leftToFloor(p.p_left));
      ctx.fillStyle = PERSON;
      ctx.beginPath();
      ctx.arc(pu, pv, 7, 0, 2 * Math.PI);
      ctx.fill();
      ctx.font = '13px sans-serif';
      ctx.fillText(personLabel(p), pu + 10, pv + 4);
      ++S.drawn.mapPeople;
    }
  }

  function mapZonePath(ctx, z) {
    ctx.beginPath();
    if (z.box) {
      const [u0, v0] = toMap(z.box.x[0], z.box.y[1]);
      ctx.rect(u0, v0, (z.box.x[1] - z.box.x[0]) * S.view.s, (z.box.y[1] - z.box.y[0]) * S.view.s);
    } else {
      ctx.arc(...toMap(0, 0), z.distance_m * S.view.s, 0, 2 * Math.PI);
    }
  }

  // ---- dragging on the map ----
  function canvasPoint(canvas, e) {  // a mouse event in the canvas's own pixels
    const r = canvas.getBoundingClientRect();
    return [(e.clientX - r.left) * canvas.width / r.width, (e.clientY - r.top) * canvas.height / r.height];
  }

  // What the mouse at canvas pixel (u, v) would grab: the nearest edge within HIT_PX, else the
  // inside of the smallest box under it.
  function hitTest(u, v) {
    let best = null;
    const offer = (zone, mode, edges, d) => { if (d <= HIT_PX && (!best || d < best.d)) best = {zone, mode, edges, d}; };
    const [hu, hv] = toMap(0, 0), s = S.view.s;
    for (const z of S.zones) {
      if (!z.box) { offer(z, 'radius', null, Math.abs(Math.hypot(u - hu, v - hv) - z.distance_m * s)); continue; }
      const [u0, v1] = toMap(z.box.x[0], z.box.y[0]), [u1, v0] = toMap(z.box.x[1], z.box.y[1]);
      const inV = v >= v0 - HIT_PX && v <= v1 + HIT_PX, inU = u >= u0 - HIT_PX && u <= u1 + HIT_PX;
      const near = {x0: inV ? Math.abs(u - u0) : Infinity, x1: inV ? Math.abs(u - u1) : Infinity,
                    y0: inU ? Math.abs(v - v1) : Infinity, y1: inU ? Math.abs(v - v0) : Infinity};
      const edges = {x0: near.x0 <= HIT_PX && near.x0 <= near.x1, x1: near.x1 <= HIT_PX && near.x1 < near.x0,
                     y0: near.y0 <= HIT_PX && near.y0 <= near.y1, y1: near.y1 <= HIT_PX && near.y1 < near.y0};
      if (edges.x0 || edges.x1 || edges.y0 || edges.y1)
        offer(z, 'edges', edges, Math.min(near.x0, near.x1, near.y0, near.y1));
    }
    if (best) return best;
    const [x, y] = fromMap(u, v);
    let inside = null;
    for (const z of S.zones)
      if (z.box && x >= z.box.x[0] && x <= z.box.x[1] && y >= z.box.y[0] && y <= z.box.y[1]) {
        const area = (z.box.x[1] - z.box.x[0]) * (z.box.y[1] - z.box.y[0]);
        if (!inside || area < inside.area) inside = {zone: z, mode: 'move', edges: null, area};
      }
    return inside;
  }

  function cursorFor(hit) {
    if (!hit) return 'default';
    if (hit.mode === 'move') return 'move';
    if (hit.mode === 'radius') return 'ew-resize';
    const e = hit.edges, h = e.x0 || e.x1, v = e.y0 || e.y1;
    if (h && v) return (e.x0 === e.y1) ? 'nwse-resize' : 'nesw-resize';
    return h ? 'ew-resize' : 'ns-resize';
  }

  function applyDrag(u, v) {
    const d = S.drag, z = d.zone, o = d.orig;
    const [x, y] = fromMap(u, v);
    const dx = snap(x - d.start[0]), dy = snap(y - d.start[1]);
    if (d.mode === 'radius') {
      const grown = snap(Math.hypot(x, y) - Math.hypot(d.start[0], d.start[1]));
      z.distance_m = round3(Math.max(MIN_SIZE_M, o.distance_m + grown));
    } else if (d.mode === 'move') {
      z.box.x = [round3(o.box.x[0] + dx), round3(o.box.x[1] + dx)];
      z.box.y = [round3(o.box.y[0] + dy), round3(o.box.y[1] + dy)];
    } else {
      const e = d.edges, b = clone(o.box);
      if (e.x0) b.x[0] = Math.min(round3(o.box.x[0] + dx), round3(b.x[1] - MIN_SIZE_M));
      if (e.x1) b.x[1] = Math.max(round3(o.box.x[1] + dx), round3(b.x[0] + MIN_SIZE_M));
      if (e.y0) b.y[0] = Math.min(round3(o.box.y[0] + dy), round3(b.y[1] - MIN_SIZE_M));
      if (e.y1) b.y[1] = Math.max(round3(o.box.y[1] + dy), round3(b.y[0] + MIN_SIZE_M));
      z.box = b;
    }
  }

  function onMapDown(e) {
    if (e.button !== 0 || !S.view) return;
    const [u, v] = canvasPoint($('map'), e);
    const hit = hitTest(u, v);
    if (!hit) return;
    e.preventDefault();
    S.drag = {zone: hit.zone, mode: hit.mode, edges: hit.edges, start: fromMap(u, v), orig: clone(hit.zone)};
    redraw();
  }
  function onMove(e) {
    const [u, v] = canvasPoint($('map'), e);
    if (S.drag) {
      applyDrag(u, v);
      showZones();
      redraw();
      return;
    }
    if (!S.view || e.target !== $('map')) return;
    const hit = hitTest(u, v);
    $('map').style.cursor = cursorFor(hit);
    if ((hit && hit.zone) !== (S.hover && S.hover.zone)) { S.hover = hit; drawMap(); }
  }
  function onUp() {
    if (!S.drag) return;
    S.drag = null;
    showZones();
    redraw();
    check();
  }

  // ---- the side panel ----
  function showZones() {
    const body = $('zones').querySelector('tbody');
    body.textContent = '';
    for (const z of [...S.zones].sort(byStrictness).reverse()) {
      const tr = document.createElement('tr');
      const shape = z.box ? 'box x [' + z.box.x.map((v) => v.toFixed(2)).join(', ') + '] y [' +
                            z.box.y.map((v) => v.toFixed(2)).join(', ') + '] m'
                          : 'disc r ' + z.distance_m.toFixed(2) + ' m';
      const h = S.coverageHeight >= 0 ? S.coverageHeight : checkHeightIndex();
      const n = zoneCoverage(z, h);
      const unseen = n ? pct(n.share, 1) + (n.beyond ? '*' : '') : '-';
      for (const [text, cls] of [[z.name, ''], [z.kind, z.kind], [shape, ''], [unseen, 'unseen']]) {
        const td = document.createElement('td');
        td.textContent = text;
        if (cls) td.className = cls;
        tr.appendChild(td);
      }
      body.appendChild(tr);
    }
    const hs = S.coverageHeight >= 0 ? S.coverageHeight : checkHeightIndex();
    $('unseen-head').textContent = S.coverage && S.coverage.available && hs >= 0
      ? 'unseen at ' + S.coverage.heights_m[hs].toFixed(1) + ' m' : 'unseen';
    showIso();
    showCoverage();
  }

  function showIso() {
    const g = S.geometry, iso = g.iso13855, el = $('iso');
    const stop = S.zones.find((z) => z.kind === 'stop');
    const lines = ['S = K T + C = ' + iso.k_mm_s + ' mm/s x ' + iso.t_s.toFixed(3) + ' s + ' +
                   iso.c_mm + ' mm = ' + iso.s_m.toFixed(3) + ' m',
                   '  T = response ' + iso.response_time_ms + ' ms + stopping ' + iso.stop_time_ms + ' ms'];
    let ok = false;
    if (!stop) {
      lines.push('no stop zone: the monitor refuses to start');
    } else {
      const r = reach(stop);
      ok = r >= iso.s_m;
      lines.push('stop zone "' + stop.name + '" reaches ' + r.toFixed(3) + ' m from the hazard: ' +
                 (ok ? 'OK (>= S)' : 'TOO SMALL (< S)' + (g.allow_short_stop_zone
                   ? ': runs only because allow_short_stop_zone is set'
                   : ': the monitor refuses to start with it')));
    }
    el.textContent = lines.join('\n');
    el.className = ok ? 'ok' : 'bad';
  }

  function setStatus(id, text, good) {
    const el = $(id);
    el.textContent = text;
    el.className = 'status ' + (good === undefined ? '' : good ? 'ok' : 'bad');
  }

  // ---- requests ----
  // With a read token (--view-token), the page is opened as /setup/?token=T: every request of
  // the page carries it the same way.
  const QUERY = new URLSearchParams(location.search).get('token')
    ? '?token=' + encodeURIComponent(new URLSearchParams(location.search).get('token')) : '';
  const withQuery = (path, more) => path + (QUERY ? QUERY + (more ? '&' + more : '') : (more ? '?' + more : ''));
  async function getJson(path) {
    const r = await fetch(withQuery(path), {cache: 'no-store'});
    if (!r.ok) throw new Error(path + ': ' + r.status);
    return r.json();
  }
  async function post(path, body) {
    const token = $('token').value.trim();
    if (!token) return {status: 0, data: {error: 'enter the write token (printed by headloc-monitor on stderr)'}};
    const r = await fetch(withQuery(path), {method: 'POST', cache: 'no-store', body: JSON.stringify(body),
                                 headers: {'Content-Type': 'application/json', 'Authorization': 'Bearer ' + token}});
    const text = await r.text();
    let data;
    try { data = JSON.parse(text); } catch (e) { data = {error: text.trim()}; }
    return {status: r.status, data};
  }

  async function check() {  // the server's start-up validation of the zones, nothing written
    const r = await post('zones', {zones: S.zones, dry_run: true});
    if (r.status !== 200) {
      S.serverCoverage = null;
      setStatus('validation', (r.status ? r.status + ': ' : '') + r.data.error, false);
      return;
    }
    S.serverCoverage = r.data.coverage;
    const warnings = overrides(r.data);
    if (!warnings.length)
      setStatus('validation', 'valid: the monitor would start with these zones' + coverageLine(r.data.coverage), true);
    else
      setStatus('validation', 'WARNING: the monitor would start with these zones only because of an ' +
                'override:\n' + warnings.join('\n'), false);
  }

  // What the server's answer says only an override lets start (the start-up's own words).
  function overrides(answer) {
    const w = [];
    if (answer.stop_zone && answer.stop_zone.short)
      w.push('stop zone "' + answer.stop_zone.name + '" reaches ' + answer.stop_zone.reach_m.toFixed(3) +
             ' m < ISO 13855 S ' + answer.stop_zone.minimum_m.toFixed(3) + ' m (allow_short_stop_zone is set)');
    const cov = answer.coverage;
    if (cov && !cov.passed)
      for (const b of cov.blind)
        w.push(b + ' (more than ' + pct(cov.max_uncovered_stop_share, 0) + '): a person there is NOT ' +
               'seen (coverage.warn_only is set)');
    return w;
  }
  function coverageLine(cov) {  // the server's figures for the stop zones
    if (!cov) return '';
    const i = cov.heights_m.findIndex((h) => Math.abs(h - cov.height_m) < 1e-3);
    return cov.zones.filter((z) => z.kind === 'stop').map((z) => '\n  stop zone "' + z.name + '": ' +
      pct(z.uncovered_share[i], 1) + ' not seen at ' + cov.height_m.toFixed(1) + ' m (limit ' +
      pct(cov.max_uncovered_stop_share, 0) + ')').join('');
  }

  async function save() {
    setStatus('status', 'saving...');
    const r = await post('zones', {zones: S.zones});
    if (r.status !== 200) { setStatus('status', 'not saved: ' + (r.status ? r.status + ': ' : '') + r.data.error, false); return; }
    const warnings = overrides(r.data);
    setStatus('status', 'saved to ' + r.data.config + ' (the previous file kept as ' + r.data.backup +
              '); applies at the next start of the monitor' +
              (warnings.length ? '\nWARNING: it starts only because of an override:\n' + warnings.join('\n') : ''),
              !warnings.length);
    await loadGeometry(false);
  }

  async function pickHazard(e) {
    if (!S.picking) return;
    const [u, v] = canvasPoint($('image'), e);
    const r = await post('hazard', {u, v, dry_run: true});
    if (r.status !== 200) {
      S.pendingHazard = null;
      $('save-hazard').hidden = true;
      setStatus('hazard-status', (r.status ? r.status + ': ' : '') + r.data.error, false);
    } else {
      S.pendingHazard = {...r.data, u, v};
      $('save-hazard').hidden = false;
      setStatus('hazard-status', 'hazard at [' + r.data.hazard_left.map((x) => x.toFixed(3)).join(', ') +
                '] m, ' + r.data.height_m.toFixed(2) + ' m above the floor (disparity ' +
                r.data.disparity_px.toFixed(2) + ' px)', true);
    }
    redraw();
  }

  async function saveHazard() {
    const p = S.pendingHazard;
    if (!p) return;
    const r = await post('hazard', {u: p.u, v: p.v, dry_run: false});
    if (r.status !== 200) { setStatus('hazard-status', 'not saved: ' + r.data.error, false); return; }
    setStatus('hazard-status', 'hazard saved (previous file kept as ' + r.data.backup + '); zones now ' +
              'surround it; applies at the next start', true);
    S.pendingHazard = null;
    S.picking = false;
    $('place-hazard').classList.remove('active');
    $('save-hazard').hidden = true;
    await loadGeometry(true);
  }

  async function loadGeometry(refit) {
    S.geometry = await getJson('geometry.json');
    S.zones = clone(S.geometry.zones);
    $('config').textContent = S.geometry.config;
    if (S.geometry.file_error) setStatus('validation', 'the config file does not load: ' + S.geometry.file_error, false);
    if (refit || !S.view) fitView();
    showZones();
    redraw();
  }

  async function pollLive() {
    try {
      S.live = await getJson('live.json');
      const st = $('state');
      st.textContent = S.live.state;
      st.className = 'state ' + S.live.state;
      $('frame').textContent = 'frame ' + S.live.frame + (S.live.nearest_m === null ? '' : '  nearest ' + S.live.nearest_m.toFixed(2) + ' m') +
        (S.live.faults.length ? '  faults: ' + S.live.faults.join(', ') : '');
      $('ended').textContent = S.live.ended ? 'source ended (' + S.live.ended + '): showing the last frame' : '';
      if (!S.drag) redraw();
    } catch (e) {
      $('state').textContent = 'monitor unreachable';
      $('state').className = 'state FAULT';
    }
    setTimeout(pollLive, 300);
  }

  function pollImage() {
    const img = new Image();
    img.onload = () => { S.image = img; if (!S.drag) drawImage(); setTimeout(pollImage, 400); };
    img.onerror = () => setTimeout(pollImage, 1000);
    img.src = withQuery('frame.jpg', 'n=' + Date.now());
  }

  function redraw() { drawImage(); drawMap(); }

  async function start() {
    const hash = new URLSearchParams(location.hash.slice(1));
    if (hash.get('token')) {
      $('token').value = hash.get('token');
      history.replaceState(null, '', location.pathname + location.search);  // not in the address bar
    }
    $('map').addEventListener('mousedown', onMapDown);
    window.addEventListener('mousemove', onMove);
    window.addEventListener('mouseup', onUp);
    $('grid').addEventListener('change', redraw);
    $('save').addEventListener('click', save);
    $('revert').addEventListener('click', () => { S.zones = clone(S.geometry.zones); showZones(); redraw(); check(); });
    $('place-hazard').addEventListener('click', () => {
      S.picking = !S.picking;
      $('place-hazard').classList.toggle('active', S.picking);
      setStatus('hazard-status', S.picking ? 'click on the robot base in the image' : '');
    });
    $('image').addEventListener('click', pickHazard);
    $('save-hazard').addEventListener('click', saveHazard);
    S.map = await getJson('map.json');
    buildMapCanvas();
    try {
      S.coverage = await getJson('coverage.json');
      S.coverageError = checkCoverage(S.coverage);
    } catch (e) {
      S.coverageError = e.message;
    }
    if (S.coverageError) S.coverage = {available: false, reason: S.coverageError};
    buildCoverageCanvases();
    const select = $('coverage-height');
    if (S.coverage.available) {
      S.coverage.heights_m.forEach((h, i) => {
        const o = document.createElement('option');
        o.value = String(i);
        o.textContent = h.toFixed(1) + ' m';
        select.appendChild(o);
      });
      S.coverageHeight = checkHeightIndex();  // the start-up check's height (1.0 m) first
      select.value = String(S.coverageHeight);
    }
    select.addEventListener('change', () => {
      S.coverageHeight = select.value === 'off' ? -1 : Number(select.value);
      showZones();
      drawMap();
    });
    await loadGeometry(true);
    pollLive();
    pollImage();
    check();
    S.ready = true;
  }

  // For the browser test (tests/monitor/setup_browser_test.py) and a curious user's console.
  window.headlocSetup = {
    ready: () => S.ready,
    drawn: () => clone(S.drawn),
    zones: () => clone(S.zones),
    live: () => S.live && clone(S.live),
    // The page (client) coordinates of floor point (x, y) on the map.
    mapToClient: (x, y) => {
      const c = $('map'), r = c.getBoundingClientRect(), [u, v] = toMap(x, y);
      return {x: r.left + u * r.width / c.width, y: r.top + v * r.height / c.height};
    },
    // Client pixels per metre on the map.
    mapScale: () => S.view.s * $('map').getBoundingClientRect().width / $('map').width,
    // The page (client) coordinates of a point of the left rectified frame on the image.
    imageToClient: (p) => {
      const c = $('image'), r = c.getBoundingClientRect(), px = project(p);
      return px && {x: r.left + px[0] * r.width / c.width, y: r.top + px[1] * r.height / c.height};
    },
    hazard: () => S.geometry.hazard_left,
    pendingHazard: () => S.pendingHazard && clone(S.pendingHazard),
    // The map canvas pixel of person i's measured point.
    personOnMap: (i) => toMap(...leftToFloor(S.live.people[i].p_left)),
    // The coverage layer: the selected height's index (-1: off), the map's heights, and each
    // zone's cells and unseen share at height index h (default: the start-up check's height).
    coverage: (h) => {
      const c = S.coverage, i = h === undefined ? checkHeightIndex() : h;
      return {available: !!(c && c.available), error: S.coverageError, selected: S.coverageHeight,
              heights_m: c && c.heights_m, checkHeight: checkHeightIndex(),
              limit: c && c.available ? c.check.max_uncovered_stop_share : null,
              zones: S.zones.map((z) => zoneCoverage(z, i))};
    },
    serverCoverage: () => S.serverCoverage && clone(S.serverCoverage),
    // Why a coverage.json would be refused ('' when it is used).
    checkCoverage: (c) => checkCoverage(c),
    // The map canvas pixel of the centre of coverage cell (row, col).
    coverageCellOnMap: (row, col) => {
      const c = S.coverage;
      return toMap(c.x0_m + (col + 0.5) * c.cell_m, c.y0_m + (row + 0.5) * c.cell_m);
    },
  };

  start().catch((e) => setStatus('status', 'the page could not start: ' + e.message, false));
})();
