// dresser report viewer: reads the scene JSON embedded in the page and shows it with three.js (DRESSER_THREE,
// vendored). Layers can be toggled, the source and the result shown side by side or overlaid, coloured by a QA
// measure. Everything is in the page: no request leaves it. URL hash options (used by `dresser render`):
//   #still=1&view=front|side|back&mode=side|overlay&result=N&color=NAME&hide=id,id&show=id,id&xray=1
(function () {
  'use strict';
  const T = window.DRESSER_THREE;
  const S = JSON.parse(document.getElementById('dresser-scene').textContent);
  const hash = new URLSearchParams(window.location.hash.slice(1));
  if (hash.get('still') === '1') document.body.classList.add('still');

  function bytes(b64) {
    const s = window.atob(b64);
    const u = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u;
  }

  function positions(b64, box) {
    const q = new Uint16Array(bytes(b64).buffer);
    const lo = box[0], hi = box[1];
    const step = [0, 1, 2].map((a) => (hi[a] - lo[a]) / 65535);
    const out = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) out[i] = lo[i % 3] + q[i] * step[i % 3];
    return out;
  }

  const vertexColorMaterials = new Map();

  function build(L) {
    const g = new T.BufferGeometry();
    g.setAttribute('position', new T.BufferAttribute(positions(L.pos, L.box), 3));
    if (L.index) {
      const u = bytes(L.index);
      g.setIndex(new T.BufferAttribute(L.index_type === 'u16' ? new Uint16Array(u.buffer) : new Uint32Array(u.buffer), 1));
    } else if (L.counts) {
      // strands: consecutive points, a segment between neighbours of the same strand
      const u = bytes(L.counts);
      const counts = L.counts_type === 'u16' ? new Uint16Array(u.buffer) : new Uint32Array(u.buffer);
      let m = 0;
      for (const c of counts) m += Math.max(c - 1, 0);
      const idx = L.n > 65535 ? new Uint32Array(2 * m) : new Uint16Array(2 * m);
      let k = 0, start = 0;
      for (const c of counts) {
        for (let j = 0; j + 1 < c; j++) {
          idx[k++] = start + j;
          idx[k++] = start + j + 1;
        }
        start += c;
      }
      g.setIndex(new T.BufferAttribute(idx, 1));
    }
    const opacity = L.opacity === undefined ? 1 : L.opacity;
    let obj;
    if (L.kind === 'mesh') {
      g.computeVertexNormals();
      obj = new T.Mesh(g, new T.MeshStandardMaterial({
        color: L.color, roughness: 0.85, metalness: 0, side: T.DoubleSide, transparent: opacity < 1, opacity,
        polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,
      }));
    } else if (L.kind === 'lines' || L.kind === 'strands') {
      obj = new T.LineSegments(g, new T.LineBasicMaterial({ color: L.color, transparent: opacity < 1, opacity }));
    } else {
      obj = new T.Points(g, new T.PointsMaterial({ color: L.color, size: L.size || 5, sizeAttenuation: false }));
      obj.renderOrder = 10;
      obj.material.depthTest = false;
    }
    obj.userData = { layer: L, plain: obj.material, colors: {} };
    for (const [name, b64] of Object.entries(L.colors || {})) {
      obj.userData.colors[name] = new T.BufferAttribute(bytes(b64), 3, true);
    }
    return obj;
  }

  function colorMaterial(obj) {
    if (!vertexColorMaterials.has(obj)) {
      const m = obj.userData.plain.clone();
      m.vertexColors = true;
      m.color = new T.Color(0xffffff);
      vertexColorMaterials.set(obj, m);
    }
    return vertexColorMaterials.get(obj);
  }

  // ---------------------------------------------------------------------------------------------------------
  const box = document.getElementById('viewport');
  let renderer;
  try {
    renderer = new T.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    box.textContent = 'This browser cannot show WebGL; the numbers below are complete without it.';
    throw e;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.outputColorSpace = T.SRGBColorSpace;
  box.appendChild(renderer.domElement);
  const scene = new T.Scene();
  scene.background = new T.Color(S.background || '#f3f2ee');
  scene.add(new T.HemisphereLight(0xffffff, 0x77736a, 1.9));
  const camera = new T.PerspectiveCamera(28, 1, 1e-4, 1e4);
  const key = new T.DirectionalLight(0xffffff, 1.7);
  key.position.set(0.6, 0.8, 0);
  camera.add(key);
  camera.add(key.target);
  key.target.position.set(0, 0, -1);
  scene.add(camera);
  const controls = new T.OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;

  const panels = [];  // panels[0] = source, panels[1 + i] = result i
  function panel(layers) {
    const group = new T.Group();
    const objects = {};
    for (const L of layers) {
      const o = build(L);
      o.visible = L.visible !== false;
      objects[L.id] = o;
      group.add(o);
    }
    scene.add(group);
    return { group, objects };
  }
  panels.push(panel(S.source.layers));
  for (const R of S.results) panels.push(panel(R.layers));
  // panels in different units: each scaled to the size of the first result's panel, about its own centre
  const inner = panels.map((p) => {
    const g = new T.Group();
    while (p.group.children.length) g.add(p.group.children[0]);
    p.group.add(g);
    return g;
  });
  if (S.normalize_panels) {
    const sizes = inner.map((g) => new T.Box3().setFromObject(g));
    const ref = sizes[Math.min(1, sizes.length - 1)];
    const refSize = ref.getSize(new T.Vector3()).length();
    const refCenter = ref.getCenter(new T.Vector3());
    inner.forEach((g, i) => {
      if (sizes[i].isEmpty()) return;
      const k = refSize / Math.max(sizes[i].getSize(new T.Vector3()).length(), 1e-30);
      const c = sizes[i].getCenter(new T.Vector3());
      g.scale.setScalar(k);
      g.position.copy(refCenter).addScaledVector(c, -k);
    });
  }

  let currentView = hash.get('view') || 'front';
  const state = {
    mode: hash.get('mode') || 'side',
    result: Math.min(Math.max(parseInt(hash.get('result') || '0', 10) || 0, 0), S.results.length - 1),
    color: hash.get('color') || S.default_coloring || 'plain',
    xray: hash.get('xray') === '1',
    hidden: new Set(),
  };
  for (const p of panels) {
    for (const [id, o] of Object.entries(p.objects)) if (!o.visible) state.hidden.add(id);
  }
  for (const id of (hash.get('hide') || '').split(',').filter(Boolean)) state.hidden.add(id);
  for (const id of (hash.get('show') || '').split(',').filter(Boolean)) state.hidden.delete(id);

  const up = new T.Vector3().fromArray(S.up || [0, 1, 0]);
  const front = new T.Vector3().fromArray(S.front || [0, 0, 1]);
  function axes(view) {
    // camera direction (from the target towards the camera) and the picture's right, for a named view
    const side = new T.Vector3().crossVectors(up, front);
    const dir = view === 'side' ? side : view === 'back' ? front.clone().negate() : front.clone();
    return { dir, right: new T.Vector3().crossVectors(up, dir).normalize() };
  }

  function extent(axis) {
    // width of the widest panel along the picture's right axis
    let w = 0;
    scene.updateMatrixWorld(true);
    for (const p of panels) {
      const b = new T.Box3().setFromObject(p.group.children[0]);
      if (b.isEmpty()) continue;
      let a = Infinity, z = -Infinity;
      for (let c = 0; c < 8; c++) {
        const v = new T.Vector3(c & 1 ? b.max.x : b.min.x, c & 2 ? b.max.y : b.min.y, c & 4 ? b.max.z : b.min.z);
        const d = v.dot(axis) - p.group.position.dot(axis);
        a = Math.min(a, d);
        z = Math.max(z, d);
      }
      w = Math.max(w, z - a);
    }
    return w || 1;
  }

  function apply() {
    const { right } = axes(currentView);
    const offset = state.mode === 'side' ? 0.55 * extent(right) : 0;
    panels.forEach((p, i) => {
      p.group.visible = i === 0 || i === state.result + 1;
      p.group.position.copy(right).multiplyScalar(i === 0 ? -offset : offset);
      for (const [id, o] of Object.entries(p.objects)) {
        const L = o.userData.layer;
        o.visible = !state.hidden.has(id);
        const attr = o.userData.colors[state.color];
        if (attr) {
          o.geometry.setAttribute('color', attr);
          o.material = colorMaterial(o);
        } else {
          o.material = o.userData.plain;
        }
        if (L.skin) {
          o.material.transparent = state.xray || (L.opacity !== undefined && L.opacity < 1);
          o.material.opacity = state.xray ? 0.3 : (L.opacity === undefined ? 1 : L.opacity);
          o.material.depthWrite = !state.xray;
          o.material.needsUpdate = true;
        }
      }
    });
    for (const el of document.querySelectorAll('[data-result]')) {
      el.hidden = parseInt(el.dataset.result, 10) !== state.result;
    }
    legend();
    render();
  }

  function legend() {
    const el = document.getElementById('legend');
    if (!el) return;
    const c = S.colorings[state.color];
    if (!c) {
      el.hidden = true;
      return;
    }
    el.hidden = false;
    const stops = c.stops.map(([t, col]) => `${col} ${(100 * t).toFixed(1)}%`).join(', ');
    el.innerHTML = '';
    const title = document.createElement('div');
    title.textContent = c.label;
    const bar = document.createElement('div');
    bar.className = 'bar';
    bar.style.background = `linear-gradient(to right, ${stops})`;
    const ends = document.createElement('div');
    ends.className = 'ends';
    for (const text of [c.min_label, c.max_label]) {
      const s = document.createElement('span');
      s.textContent = text;
      ends.appendChild(s);
    }
    el.append(title, bar, ends);
  }

  function visibleBox() {
    const b = new T.Box3();
    scene.updateMatrixWorld(true);
    panels.forEach((p) => {
      if (p.group.visible) b.expandByObject(p.group);
    });
    return b;
  }

  function setView(name) {
    currentView = name;
    apply();
    const b = visibleBox();
    if (b.isEmpty()) return;
    const { dir, right } = axes(name);
    const center = b.getCenter(new T.Vector3());
    const ext = [[Infinity, -Infinity], [Infinity, -Infinity], [Infinity, -Infinity]];
    for (let c = 0; c < 8; c++) {
      const p = new T.Vector3(c & 1 ? b.max.x : b.min.x, c & 2 ? b.max.y : b.min.y, c & 4 ? b.max.z : b.min.z).sub(center);
      [right, up, dir].forEach((axis, k) => {
        const d = p.dot(axis);
        ext[k][0] = Math.min(ext[k][0], d);
        ext[k][1] = Math.max(ext[k][1], d);
      });
    }
    const half = ext.map(([lo, hi]) => Math.max(Math.abs(lo), Math.abs(hi)));
    const vfov = (camera.fov * Math.PI) / 360;
    const hfov = Math.atan(Math.tan(vfov) * camera.aspect);
    const dist = 1.06 * Math.max(half[1] / Math.tan(vfov), half[0] / Math.tan(hfov)) + half[2];
    camera.up.copy(up);
    camera.position.copy(center).addScaledVector(dir, dist);
    camera.near = dist / 1000;
    camera.far = dist * 10;
    camera.updateProjectionMatrix();
    controls.target.copy(center);
    controls.update();
    render();
  }

  function resize() {
    const w = Math.max(box.clientWidth, 1), h = Math.max(box.clientHeight, 1);
    renderer.setSize(w, h, false);
    renderer.domElement.style.width = '100%';
    renderer.domElement.style.height = '100%';
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    render();
  }

  let frames = 0;
  function render() {
    renderer.render(scene, camera);
    frames += 1;
  }
  controls.addEventListener('change', render);

  // ---------------------------------------------------------------------------------------------------------
  function on(id, event, fn) {
    const el = document.getElementById(id);
    if (el) el.addEventListener(event, fn);
    return el;
  }
  for (const el of document.querySelectorAll('input[data-layer]')) {
    el.checked = !state.hidden.has(el.dataset.layer);
    el.addEventListener('change', () => {
      if (el.checked) state.hidden.delete(el.dataset.layer);
      else state.hidden.add(el.dataset.layer);
      apply();
    });
  }
  for (const mode of ['side', 'overlay']) {
    const el = on(`mode-${mode}`, 'change', () => {
      state.mode = mode;
      apply();
      setView(currentView);
    });
    if (el) el.checked = state.mode === mode;
  }
  for (const v of ['front', 'side', 'back']) {
    on(`view-${v}`, 'click', () => {
      currentView = v;
      setView(v);
    });
  }
  const colorSel = on('color-by', 'change', (e) => {
    state.color = e.target.value;
    apply();
  });
  if (colorSel) colorSel.value = state.color in S.colorings ? state.color : 'plain';
  const resultSel = on('result', 'change', (e) => {
    state.result = parseInt(e.target.value, 10);
    apply();
  });
  if (resultSel) resultSel.value = String(state.result);
  const xray = on('xray', 'change', (e) => {
    state.xray = e.target.checked;
    apply();
  });
  if (xray) xray.checked = state.xray;

  window.addEventListener('resize', resize);
  resize();
  apply();
  setView(currentView);
  window.dresserViewer = {
    setLayer(id, visible) {
      if (visible) state.hidden.delete(id);
      else state.hidden.add(id);
      const el = document.querySelector(`input[data-layer="${CSS.escape(id)}"]`);
      if (el) el.checked = visible;
      apply();
    },
    setView(v) {
      currentView = v;
      setView(v);
    },
    setMode(m) {
      state.mode = m;
      apply();
      setView(currentView);
    },
    layers: () => panels.flatMap((p) => Object.keys(p.objects)),
    frames: () => frames,
  };
  document.documentElement.dataset.ready = '1';
})();
