// Foresight replay report: draws the data WriteReport embedded (client/report.cc). Every position
// is already in the world frame W (z up, metres); the page only places what it is given.
(function () {
  'use strict';

  const body = document.body;
  const data = JSON.parse(document.getElementById('foresight-data').textContent);
  const ticks = data.ticks;
  const palette = ['#1b9e77', '#d95f02', '#7570b3', '#e7298a', '#66a61e', '#e6ab02', '#a6761d', '#666666'];

  function showError(message) {
    body.dataset.error = message;
    const box = document.getElementById('error');
    box.textContent = message;
    box.style.display = 'block';
  }

  function el(tag, attrs, text) {
    const e = document.createElementNS(tag === 'svg' || attrs.svg ? 'http://www.w3.org/2000/svg' : 'http://www.w3.org/1999/xhtml', tag);
    for (const k of Object.keys(attrs)) if (k !== 'svg') e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function fillTable(table, rows) {
    table.textContent = '';
    for (const [k, v] of rows) {
      const tr = document.createElement('tr');
      tr.appendChild(el('th', {}, k));
      tr.appendChild(el('td', {}, v));
      table.appendChild(tr);
    }
  }

  function fmt(v, digits) {
    return v === null || v === undefined || Number.isNaN(v) ? '-' : Number(v).toFixed(digits);
  }

  // Probability -> colour, blue (low) to red (high), over [threshold, 1].
  const stops = [[0.17, 0.48, 0.71], [0.67, 0.85, 0.91], [1.0, 1.0, 0.75], [0.99, 0.68, 0.38], [0.84, 0.1, 0.11]];
  function probabilityColour(p, low) {
    const s = Math.min(1, Math.max(0, (p - low) / Math.max(1e-6, 1 - low))) * (stops.length - 1);
    const i = Math.min(stops.length - 2, Math.floor(s));
    const f = s - i;
    const a = stops[i], b = stops[i + 1];
    return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])];
  }

  // A summary value for display: numbers to 4 significant digits, objects as "key value" pairs.
  function describe(v) {
    if (typeof v === 'number') return Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)));
    if (v === null || typeof v !== 'object') return String(v);
    return Object.keys(v).map(k => k + ' ' + describe(v[k])).join(', ');
  }

  // ---- summary and title ----
  document.getElementById('title').textContent = data.title;
  const summaryRows = [];
  for (const k of Object.keys(data.summary || {})) {
    const v = data.summary[k];
    summaryRows.push([k, describe(v)]);
  }
  fillTable(document.getElementById('summary'), summaryRows);
  const threshold = data.summary && data.summary.occupancy_threshold ? data.summary.occupancy_threshold : 0.05;
  document.getElementById('legend-min').textContent = fmt(threshold, 2);

  // ---- 2-D charts (SVG) ----
  function lineChart(svg, series, yLabel) {
    const W = 600, H = 260, L = 56, R = 120, T = 12, B = 34;
    svg.setAttribute('viewBox', '0 0 ' + W + ' ' + H);
    const xs = ticks.map(t => t.tick);
    const xMin = xs.length ? xs[0] : 0, xMax = xs.length ? xs[xs.length - 1] : 1;
    let yMax = 0;
    for (const s of series) for (const v of s.values) if (v !== null && v > yMax) yMax = v;
    if (yMax <= 0) yMax = 1;
    const x = v => L + (W - L - R) * (xMax > xMin ? (v - xMin) / (xMax - xMin) : 0.5);
    const y = v => T + (H - T - B) * (1 - v / yMax);
    svg.appendChild(el('line', {svg: 1, x1: L, y1: y(0), x2: W - R, y2: y(0), stroke: '#888'}));
    svg.appendChild(el('line', {svg: 1, x1: L, y1: T, x2: L, y2: y(0), stroke: '#888'}));
    for (let i = 0; i <= 4; ++i) {
      const v = yMax * i / 4;
      svg.appendChild(el('text', {svg: 1, x: L - 4, y: y(v) + 4, 'text-anchor': 'end', 'font-size': 10}, v.toPrecision(3)));
    }
    for (let i = 0; i <= 5; ++i) {
      const v = xMin + (xMax - xMin) * i / 5;
      svg.appendChild(el('text', {svg: 1, x: x(v), y: H - B + 14, 'text-anchor': 'middle', 'font-size': 10}, Math.round(v)));
    }
    svg.appendChild(el('text', {svg: 1, x: (L + W - R) / 2, y: H - 4, 'text-anchor': 'middle', 'font-size': 11}, 'tick'));
    svg.appendChild(el('text', {svg: 1, x: 12, y: T + (H - T - B) / 2, 'font-size': 11,
      transform: 'rotate(-90 12 ' + (T + (H - T - B) / 2) + ')', 'text-anchor': 'middle'}, yLabel));
    series.forEach((s, k) => {
      let d = '';
      let pen = false;
      s.values.forEach((v, i) => {
        if (v === null) { pen = false; return; }
        d += (pen ? 'L' : 'M') + x(xs[i]).toFixed(1) + ' ' + y(v).toFixed(1);
        pen = true;
      });
      svg.appendChild(el('path', {svg: 1, d: d, fill: 'none', stroke: s.colour || palette[k % palette.length], 'stroke-width': 1.6}));
      svg.appendChild(el('rect', {svg: 1, x: W - R + 8, y: T + 14 * k, width: 10, height: 3, fill: s.colour || palette[k % palette.length]}));
      svg.appendChild(el('text', {svg: 1, x: W - R + 22, y: T + 14 * k + 5, 'font-size': 10}, s.name));
    });
    const cursor = el('line', {svg: 1, x1: L, y1: T, x2: L, y2: y(0), stroke: '#000', 'stroke-dasharray': '3 3'});
    svg.appendChild(cursor);
    return i => { const cx = x(xs[i]); cursor.setAttribute('x1', cx); cursor.setAttribute('x2', cx); };
  }

  const costSeries = data.tasks.map((name, k) => ({name: name, values: ticks.map(t => t.costs[k])}));
  const moveCostCursor = lineChart(document.getElementById('cost-chart'), costSeries, 'total cost');
  const probSeries = data.classes.map((name, k) => ({name: name, values: ticks.map(t => (t.probs[k] === undefined ? null : t.probs[k]))}));
  const moveProbCursor = lineChart(document.getElementById('prob-chart'), probSeries, 'p(class | motion)');

  // ---- 3-D view (three.js) ----
  const view = {ready: false};
  function buildView() {
    if (typeof THREE === 'undefined') throw new Error('three.js is not embedded in this report (built without npm)');
    const canvas = document.getElementById('canvas');
    const renderer = new THREE.WebGLRenderer({canvas: canvas, antialias: true, preserveDrawingBuffer: true});
    renderer.setPixelRatio(1);
    const background = new THREE.Color(0xf4f4f0);
    const scene = new THREE.Scene();
    scene.background = background;
    const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 50);
    camera.up.set(0, 0, 1);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x888877, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.2);
    sun.position.set(2, -3, 5);
    scene.add(sun);
    const grid = new THREE.GridHelper(4, 20, 0xbbbbbb, 0xdddddd);
    grid.rotation.x = Math.PI / 2;
    scene.add(grid);

    // Static obstacles.
    for (const o of data.scene.obstacles) {
      let geometry;
      if (o.type === 'box') geometry = new THREE.BoxGeometry(o.size[0], o.size[1], o.size[2]);
      else if (o.type === 'cylinder') geometry = new THREE.CylinderGeometry(o.radius, o.radius, o.length, 32).rotateX(Math.PI / 2);
      else geometry = new THREE.SphereGeometry(o.radius, 24, 16);
      const robotBody = o.name.indexOf('robot') === 0;
      const material = new THREE.MeshLambertMaterial({
        color: robotBody ? 0x9aa5b1 : (o.type === 'cylinder' ? 0xf2f2f2 : 0xb08968),
        transparent: robotBody, opacity: robotBody ? 0.35 : 1.0});
      const mesh = new THREE.Mesh(geometry, material);
      mesh.matrixAutoUpdate = false;
      mesh.matrix.fromArray(o.matrix);
      scene.add(mesh);
    }

    const maxOf = f => ticks.reduce((m, t) => Math.max(m, f(t)), 0);
    const unitSphere = new THREE.SphereGeometry(1, 16, 12);
    const tmp = new THREE.Object3D();

    // Robot collision spheres and link polyline.
    const nSpheres = data.sphere_radii.length;
    const spheres = new THREE.InstancedMesh(unitSphere, new THREE.MeshLambertMaterial({color: 0x4a6fa5, transparent: true, opacity: 0.8}), Math.max(1, nSpheres));
    spheres.count = 0;
    scene.add(spheres);
    const links = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0x1d3557}));
    links.geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * 32), 3));
    scene.add(links);

    // Human capsules: a cylinder and two end spheres each.
    const maxCapsules = Math.max(1, maxOf(t => t.capsules.length));
    const skin = new THREE.MeshLambertMaterial({color: 0xe0ac69});
    const shafts = new THREE.InstancedMesh(new THREE.CylinderGeometry(1, 1, 1, 20), skin, maxCapsules);
    const caps = new THREE.InstancedMesh(unitSphere, skin, 2 * maxCapsules);
    shafts.count = 0;
    caps.count = 0;
    scene.add(shafts, caps);

    // Predicted occupancy voxels.
    const g = data.grid;
    const X_WR = new THREE.Matrix4().fromArray(g.X_WR);
    const maxVoxels = Math.max(1, maxOf(t => t.voxels.length));
    const voxels = new THREE.InstancedMesh(new THREE.BoxGeometry(g.voxel_size * 0.92, g.voxel_size * 0.92, g.voxel_size * 0.92),
      new THREE.MeshLambertMaterial({transparent: true, opacity: 0.45, depthWrite: false}), maxVoxels);
    voxels.setColorAt(0, new THREE.Color(1, 1, 1));
    voxels.count = 0;
    scene.add(voxels);

    // The best plan's tool path and the tool's executed trace.
    const maxPath = Math.max(2, maxOf(t => t.tool_path.length / 3));
    const path = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0xd62828}));
    path.geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * maxPath), 3));
    const pathDots = new THREE.Points(path.geometry, new THREE.PointsMaterial({color: 0xd62828, size: 0.015}));
    scene.add(path, pathDots);
    const trace = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({color: 0x555555}));
    trace.geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * Math.max(1, ticks.length)), 3));
    ticks.forEach((t, i) => {
      const n = t.links.length;
      trace.geometry.attributes.position.setXYZ(i, t.links[n - 3], t.links[n - 2], t.links[n - 1]);
    });
    scene.add(trace);

    // Camera: orbit about the table with the mouse (drag: turn, wheel: zoom).
    const target = new THREE.Vector3(0.2, -0.9, 0.8);
    const orbit = {azimuth: 2.3, elevation: 0.8, radius: 3.4};
    function placeCamera() {
      const ce = Math.cos(orbit.elevation);
      camera.position.set(target.x + orbit.radius * ce * Math.cos(orbit.azimuth),
        target.y + orbit.radius * ce * Math.sin(orbit.azimuth), target.z + orbit.radius * Math.sin(orbit.elevation));
      camera.lookAt(target);
    }
    let drag = null;
    canvas.addEventListener('pointerdown', e => { drag = {x: e.clientX, y: e.clientY}; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener('pointerup', () => { drag = null; });
    canvas.addEventListener('pointermove', e => {
      if (!drag) return;
      orbit.azimuth -= 0.01 * (e.clientX - drag.x);
      orbit.elevation = Math.min(1.5, Math.max(-0.2, orbit.elevation + 0.01 * (e.clientY - drag.y)));
      drag = {x: e.clientX, y: e.clientY};
      render();
    });
    canvas.addEventListener('wheel', e => {
      e.preventDefault();
      orbit.radius = Math.min(10, Math.max(0.5, orbit.radius * (e.deltaY > 0 ? 1.1 : 0.9)));
      render();
    }, {passive: false});

    function resize() {
      const w = canvas.clientWidth || 800, h = canvas.clientHeight || 560;
      renderer.setSize(w, h, false);
      camera.aspect = w / h;
      camera.updateProjectionMatrix();
    }

    function render() {
      resize();
      placeCamera();
      renderer.render(scene, camera);
    }

    const up = new THREE.Vector3(0, 1, 0);
    function show(t) {
      for (let i = 0; i < nSpheres && 3 * i + 2 < t.spheres.length; ++i) {
        const r = data.sphere_radii[i];
        tmp.position.set(t.spheres[3 * i], t.spheres[3 * i + 1], t.spheres[3 * i + 2]);
        tmp.quaternion.identity();
        tmp.scale.set(r, r, r);
        tmp.updateMatrix();
        spheres.setMatrixAt(i, tmp.matrix);
      }
      spheres.count = Math.min(nSpheres, t.spheres.length / 3);
      spheres.instanceMatrix.needsUpdate = true;
      const lp = links.geometry.attributes.position;
      for (let i = 0; i < t.links.length / 3; ++i) lp.setXYZ(i, t.links[3 * i], t.links[3 * i + 1], t.links[3 * i + 2]);
      lp.needsUpdate = true;
      links.geometry.setDrawRange(0, t.links.length / 3);

      let nc = 0;
      t.capsules.forEach((c, i) => {
        const a = new THREE.Vector3(c[0], c[1], c[2]), b = new THREE.Vector3(c[3], c[4], c[5]);
        const r = c[6];
        const axis = new THREE.Vector3().subVectors(b, a);
        const len = axis.length();
        tmp.position.copy(a).add(b).multiplyScalar(0.5);
        if (len > 1e-9) tmp.quaternion.setFromUnitVectors(up, axis.clone().normalize());
        else tmp.quaternion.identity();
        tmp.scale.set(r, Math.max(len, 1e-6), r);
        tmp.updateMatrix();
        shafts.setMatrixAt(i, tmp.matrix);
        for (const p of [a, b]) {
          tmp.position.copy(p);
          tmp.quaternion.identity();
          tmp.scale.set(r, r, r);
          tmp.updateMatrix();
          caps.setMatrixAt(nc++, tmp.matrix);
        }
      });
      shafts.count = t.capsules.length;
      caps.count = nc;
      shafts.instanceMatrix.needsUpdate = true;
      caps.instanceMatrix.needsUpdate = true;

      const colour = new THREE.Color();
      const centre = new THREE.Vector3();
      const nx = g.dims[0], ny = g.dims[1];
      t.voxels.forEach((index, i) => {
        const ix = index % nx, iy = Math.floor(index / nx) % ny, iz = Math.floor(index / (nx * ny));
        centre.set(g.origin[0] + (ix + 0.5) * g.voxel_size, g.origin[1] + (iy + 0.5) * g.voxel_size,
          g.origin[2] + (iz + 0.5) * g.voxel_size).applyMatrix4(X_WR);
        tmp.position.copy(centre);
        tmp.quaternion.identity();
        tmp.scale.set(1, 1, 1);
        tmp.updateMatrix();
        voxels.setMatrixAt(i, tmp.matrix);
        const rgb = probabilityColour(t.p[i], threshold);
        voxels.setColorAt(i, colour.setRGB(rgb[0], rgb[1], rgb[2]));
      });
      voxels.count = t.voxels.length;
      voxels.instanceMatrix.needsUpdate = true;
      if (voxels.instanceColor) voxels.instanceColor.needsUpdate = true;

      const pp = path.geometry.attributes.position;
      const np = t.tool_path.length / 3;
      for (let i = 0; i < np; ++i) pp.setXYZ(i, t.tool_path[3 * i], t.tool_path[3 * i + 1], t.tool_path[3 * i + 2]);
      pp.needsUpdate = true;
      path.geometry.setDrawRange(0, np);
      trace.geometry.setDrawRange(0, ticks.indexOf(t) + 1);
      render();
      return {voxels: voxels.count, spheres: spheres.count, capsules: shafts.count};
    }

    // Pixels of the canvas that differ from the background (proof that something was drawn).
    function paintedPixels() {
      const gl = renderer.getContext();
      const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
      const px = new Uint8Array(4 * w * h);
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
      const br = Math.round(background.r * 255), bg = Math.round(background.g * 255), bb = Math.round(background.b * 255);
      let n = 0;
      for (let i = 0; i < px.length; i += 4) {
        if (Math.abs(px[i] - br) + Math.abs(px[i + 1] - bg) + Math.abs(px[i + 2] - bb) > 24) ++n;
      }
      return n;
    }

    window.addEventListener('resize', render);
    view.show = show;
    view.paintedPixels = paintedPixels;
    view.ready = true;
  }

  // ---- tick selection ----
  const slider = document.getElementById('slider');
  const label = document.getElementById('tick-label');
  slider.max = String(Math.max(0, ticks.length - 1));

  function select(i) {
    if (!ticks.length) return null;
    const t = ticks[i];
    label.textContent = 'tick ' + t.tick + ' / ' + ticks[ticks.length - 1].tick + ' (t = ' + fmt(t.time, 2) + ' s)';
    let top = -1;
    t.probs.forEach((p, k) => { if (top < 0 || p > t.probs[top]) top = k; });
    const rows = [['tick', String(t.tick)], ['time', fmt(t.time, 3) + ' s'],
      ['top class', top >= 0 ? data.classes[top] + ' (' + fmt(t.probs[top], 3) + ')' : '-'],
      ['best task', t.best >= 0 ? data.tasks[t.best] : 'none'],
      ['voxels', String(t.voxels.length)], ['latency', fmt(t.latency_ms, 1) + ' ms']];
    data.tasks.forEach((name, k) => rows.push(['cost ' + name, fmt(t.costs[k], 3)]));
    fillTable(document.getElementById('tick-info'), rows);
    moveCostCursor(i);
    moveProbCursor(i);
    return view.ready ? view.show(t) : null;
  }

  slider.addEventListener('input', () => select(Number(slider.value)));
  let timer = null;
  const play = document.getElementById('play');
  play.addEventListener('click', () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = 'Play'; return; }
    if (Number(slider.value) >= ticks.length - 1) slider.value = '0';
    play.textContent = 'Pause';
    const period = ticks.length > 1 ? 1000 * Math.max(0.03, (ticks[ticks.length - 1].time - ticks[0].time) / (ticks.length - 1)) : 100;
    timer = setInterval(() => {
      const next = Number(slider.value) + 1;
      if (next >= ticks.length) { clearInterval(timer); timer = null; play.textContent = 'Play'; return; }
      slider.value = String(next);
      select(next);
    }, period);
  });

  // ---- first render: show the tick with the most voxels, then report what was drawn ----
  try {
    buildView();
  } catch (e) {
    showError('3-D view unavailable: ' + e.message);
  }
  let first = 0;
  ticks.forEach((t, i) => { if (t.voxels.length > ticks[first].voxels.length) first = i; });
  slider.value = String(first);
  const drawn = select(first);
  if (drawn) {
    body.dataset.voxels = String(drawn.voxels);
    body.dataset.spheres = String(drawn.spheres);
    body.dataset.capsules = String(drawn.capsules);
    body.dataset.painted = String(view.paintedPixels());
  }
  body.dataset.ticks = String(ticks.length);
  body.dataset.rendered = drawn ? '1' : '0';
  document.title = data.title + (drawn ? ' [rendered]' : ' [not rendered]');
})();
