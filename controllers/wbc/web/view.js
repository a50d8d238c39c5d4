// wbc view's page: the robot's URDF drawn with three.js and urdf-loader, posed from the
// binary frames the server pushes over a WebSocket (format: docs/view.md), the overlays and
// plots from the same frames, and a stored run's frames replayed. It never polls.
// What it drew is in `window.wbcView`, for people and for the browser tests.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import URDFLoader from '/vendor/urdf-loader/src/URDFLoader.js';

const params = new URLSearchParams(location.search);
const view = (window.wbcView = {
  frames: 0,        // state frames received
  drawn: 0,         // animation frames run
  rendered: 0,      // 3D drawings made (only when what they show changed)
  robotLoaded: false,
  connected: false,
  lost: false,
  time: NaN,        // robot time of the last frame (s)
  joints: {},       // the last frame's joint positions (rad), by name
  torques: {},      // ... and torques (N m), by name
  base: 'none',     // where the base pose comes from
  basePose: null,   // the last frame's base pose (position, quaternion x y z w), if any
  baseEstimated: false,
  feet: [],         // per foot: { name, measured, contact, sole, force, cop }
  com: null,        // the CoM (world, m)
  support: [],      // the support polygon's corners (world)
  push: null,       // { at, force } while a push acts
  status: null,     // the robot's status: { time, ticksPerS, late, trips, refused, running, clients }
  events: { count: 0, last: null, log: [] },
  telemetry: null,  // { comRef, com, momentumError, jointError }
  missing: [],      // what this robot does not publish
  overlays: params.get('overlays') !== '0',
  plots: params.get('plots') !== '0',
  replay: null,     // { frames, duration, index, playing, speed } when replaying a stored run
  latencies: [],    // wall-clock send → draw (ms), the last 1000
});
if (view.plots) document.body.classList.add('plots');

const statusEl = document.getElementById('status');
const missingEl = document.getElementById('missing');
const eventsEl = document.getElementById('events');
const container = document.getElementById('scene');
// Software WebGL (SwiftShader, as in headless browsers and GPU-less servers) draws the
// model's ~10^6 triangles a few times a second at best: there, no antialiasing and one
// pixel per CSS pixel.
const software = (() => {
  const gl = document.createElement('canvas').getContext('webgl2');
  const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
  const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
  return /swiftshader|llvmpipe|software/i.test(name);
})();
view.software = software;
const renderer = new THREE.WebGLRenderer({ antialias: !software });
renderer.setPixelRatio(software ? 1 : window.devicePixelRatio);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x20242b);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 50);
camera.position.set(1.6, 0.9, 1.6);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 0.55, 0);
controls.update();
// The scene is drawn again only when what it shows changed (a still robot costs the browser
// nothing, which matters on a machine that also runs the robot).
let dirty = true;
const markDirty = () => { dirty = true; };
controls.addEventListener('change', markDirty);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(2, 4, 3);
scene.add(sun);
scene.add(new THREE.GridHelper(4, 20, 0x556070, 0x3a4250));

// The URDF is z-up, three.js y-up: the world frame turned once.
const world = new THREE.Group();
world.rotation.x = -Math.PI / 2;
scene.add(world);
const base = new THREE.Group();
world.add(base);
let robot = null;
let names = [];
let partJoints = []; // each part's joints, as indices into the frames' joints
// Without a base pose the root is drawn at the height the iCub stands at.
const defaultRootHeight = 0.6;
base.position.set(0, 0, defaultRootHeight);

// The meshes load after the URDF: `meshesLoaded` once the last of them has.
const manager = new THREE.LoadingManager();
manager.onLoad = () => { view.meshesLoaded = true; view.loadedMs = performance.now(); dirty = true; };
manager.onProgress = markDirty;
view.meshesLoaded = false;
const loader = new URDFLoader(manager);
loader.packages = { iCub: '/pkg/iCub' };
loader.load('/robot.urdf', (r) => {
  robot = r;
  base.add(robot);
  view.robotLoaded = true;
  apply();
});

// ---- overlays (world frame, z up; drawn over the meshes) --------------------------------
// Colours: unlit and distinct from the robot's, so a screenshot finds them.
const COLORS = { force: 0xff9f1c, cop: 0xffe14d, com: 0xff3df2, support: 0x3dff7a, push: 0xff2d2d };
view.colors = COLORS;
const FORCE_SCALE = 0.002; // m per N: the iCub's weight on one foot (≈ 160 N) is 0.32 m
view.forceScale = FORCE_SCALE;
const overlayGroup = new THREE.Group();
world.add(overlayGroup);
const onTop = (m) => { m.renderOrder = 10; m.material.depthTest = false; m.material.depthWrite = false; return m; };
const unlit = (color) => new THREE.MeshBasicMaterial({ color, depthTest: false, depthWrite: false });
function marker(color, radius) { return onTop(new THREE.Mesh(new THREE.SphereGeometry(radius, 16, 12), unlit(color))); }
function arrow(color) {
  const a = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), 0.1, color, 0.05, 0.03);
  onTop(a.line); onTop(a.cone);
  return a;
}
const footArrows = [arrow(COLORS.force), arrow(COLORS.force)];
const copMarkers = [marker(COLORS.cop, 0.018), marker(COLORS.cop, 0.018)];
// Over the force arrows that start at them.
for (const m of copMarkers) m.renderOrder = 11;
const comMarker = marker(COLORS.com, 0.02);
const comShadow = marker(COLORS.com, 0.012);
const comLine = onTop(new THREE.Line(new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]),
  new THREE.LineBasicMaterial({ color: COLORS.com })));
const supportLine = onTop(new THREE.LineLoop(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: COLORS.support })));
const pushArrow = arrow(COLORS.push);
for (const o of [...footArrows, ...copMarkers, comMarker, comShadow, comLine, supportLine, pushArrow]) {
  o.visible = false;
  overlayGroup.add(o);
}
const v3 = (a) => new THREE.Vector3(a[0], a[1], a[2]);
function setArrow(a, from, vec) {
  const len = vec.length();
  if (!(len > 1e-6)) { a.visible = false; return; }
  a.position.copy(from);
  a.setDirection(vec.clone().divideScalar(len));
  a.setLength(len, Math.min(0.05, 0.3 * len), Math.min(0.03, 0.2 * len));
  a.visible = true;
}
function drawOverlays() {
  overlayGroup.visible = view.overlays;
  // The ground under the CoM: the support polygon's height, else the lowest sole's.
  let ground = 0;
  if (view.support.length) ground = view.support.reduce((s, p) => s + p[2], 0) / view.support.length;
  else if (view.feet.length) ground = Math.min(...view.feet.map((f) => f.sole[2]));
  for (let k = 0; k < 2; k++) {
    const f = view.feet[k];
    if (f && f.contact && f.cop) {
      copMarkers[k].position.copy(v3(f.cop));
      copMarkers[k].visible = true;
      setArrow(footArrows[k], v3(f.cop), v3(f.force).multiplyScalar(FORCE_SCALE));
    } else {
      copMarkers[k].visible = false;
      footArrows[k].visible = false;
    }
  }
  if (view.com) {
    const c = v3(view.com), g = new THREE.Vector3(c.x, c.y, ground);
    comMarker.position.copy(c);
    comShadow.position.copy(g);
    comLine.geometry.setFromPoints([c, g]);
    comMarker.visible = comShadow.visible = comLine.visible = true;
  } else {
    comMarker.visible = comShadow.visible = comLine.visible = false;
  }
  if (view.support.length >= 2) {
    supportLine.geometry.setFromPoints(view.support.map((p) => new THREE.Vector3(p[0], p[1], p[2] + 0.002)));
    supportLine.visible = true;
  } else {
    supportLine.visible = false;
  }
  if (view.push) {
    // The arrow ends at the point the push acts at.
    const f = v3(view.push.force).multiplyScalar(FORCE_SCALE * 2);
    setArrow(pushArrow, v3(view.push.at).sub(f), f);
  } else {
    pushArrow.visible = false;
  }
}
view.setOverlays = (on) => { view.overlays = !!on; drawOverlays(); dirty = true; };

// Where a link's origin, or a world point (z up, m), is drawn, in CSS pixels from the
// page's top left (null: unknown).
function toScreen(p) {
  p.project(camera);
  const r = renderer.domElement.getBoundingClientRect();
  return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
}
view.screenOf = (link) => {
  const l = robot && robot.links[link];
  if (!l) return null;
  const p = new THREE.Vector3();
  l.getWorldPosition(p);
  return toScreen(p);
};
view.screenOfWorld = (x) => { world.updateMatrixWorld(); return toScreen(v3(x).applyMatrix4(world.matrixWorld)); };

function resize() {
  dirty = true;
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  plotCanvas.width = plotCanvas.clientWidth;
  plotCanvas.height = plotCanvas.clientHeight;
  document.getElementById('replay').style.bottom = `${window.innerHeight - container.getBoundingClientRect().bottom + 8}px`;
}

// ---- plots (canvas drawing of our own: a few line plots need no charting library) -------
const plotCanvas = document.getElementById('plot-canvas');
const partSelect = document.getElementById('part');
const HISTORY = 600; // samples kept: 10 s at 60 frames a second
// Live: the last HISTORY samples. A replay: the whole run, drawn once it is loaded, with a
// cursor at the frame shown.
const history = { t: [], torques: [], fz: [], com: [], err: [], cap: HISTORY, frozen: false };
view.history = history;
const PALETTE = ['#5ab0ff', '#ff9f1c', '#3dff7a', '#ff3df2', '#ffe14d', '#ff6b6b', '#9d8cff', '#4de1d2'];
// A sample per robot time reached: a paused (lockstep) robot's plots hold still.
function record() {
  const t = history.t;
  if (history.frozen || (t.length && !(view.time > t[t.length - 1]))) return;
  const push = (a, x) => { a.push(x); if (a.length > history.cap) a.shift(); };
  push(history.t, view.time);
  push(history.torques, names.map((n) => view.torques[n]));
  push(history.fz, view.feet.map((f) => (f.measured ? f.force[2] : NaN)));
  const tm = view.telemetry;
  push(history.com, tm ? [tm.com[0], tm.comRef[0], tm.com[1], tm.comRef[1]] : []);
  push(history.err, tm ? [tm.momentumError, tm.jointError] : []);
}
function plotPanel(ctx, x, y, w, h, title, series, values) {
  ctx.strokeStyle = '#3a4250';
  ctx.strokeRect(x + 0.5, y + 0.5, w - 1, h - 1);
  ctx.fillStyle = '#aab3c0';
  ctx.fillText(title, x + 6, y + 14);
  const t = history.t;
  let lo = Infinity, hi = -Infinity;
  for (const row of values) for (const v of row) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!(hi >= lo) || t.length < 2) { ctx.fillText('no data', x + 6, y + 30); return 0; }
  if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
  const t0 = t[0], t1 = t[t.length - 1], span = Math.max(t1 - t0, 1e-9);
  const px = (k) => x + 40 + (w - 50) * (t[k] - t0) / span;
  const py = (v) => y + h - 16 - (h - 40) * (v - lo) / (hi - lo);
  ctx.fillText(hi.toPrecision(3), x + 2, y + 34);
  ctx.fillText(lo.toPrecision(3), x + 2, y + h - 16);
  ctx.fillText(`${t0.toFixed(1)} … ${t1.toFixed(1)} s`, x + w - 110, y + h - 4);
  let drawn = 0;
  series.forEach((s, i) => {
    ctx.strokeStyle = PALETTE[i % PALETTE.length];
    ctx.beginPath();
    let started = false;
    for (let k = 0; k < values.length; k++) {
      const v = values[k][s.index];
      if (!Number.isFinite(v) || !Number.isFinite(t[k])) { started = false; continue; }
      if (started) ctx.lineTo(px(k), py(v)); else { ctx.moveTo(px(k), py(v)); started = true; }
      drawn++;
    }
    ctx.stroke();
    ctx.fillStyle = ctx.strokeStyle;
    if (view.replay && Number.isFinite(view.time)) {
      ctx.strokeStyle = '#d8dde6';
      ctx.beginPath();
      const cx = x + 40 + (w - 50) * (view.time - t0) / span;
      ctx.moveTo(cx, y + 20); ctx.lineTo(cx, y + h - 16);
      ctx.stroke();
    }
    const perRow = Math.max(1, Math.floor((w - 50) / 80));
    ctx.fillText(s.label, x + 46 + 80 * (i % perRow), y + 34 + 12 * Math.floor(i / perRow));
  });
  return drawn;
}
function drawPlots() {
  if (!view.plots) return;
  const ctx = plotCanvas.getContext('2d');
  const W = plotCanvas.width, H = plotCanvas.height;
  ctx.fillStyle = '#1b1e24';
  ctx.fillRect(0, 0, W, H);
  ctx.font = '11px sans-serif';
  const panels = [];
  // The selected part's joint torques.
  const part = Number(partSelect.value || 0);
  const tq = (partJoints[part] || []).map((k) => ({ label: names[k], index: k }));
  // A log keeps no joint torques: a replay shows none.
  const anyTorque = history.torques.some((row) => row.some(Number.isFinite));
  if (!view.replay || anyTorque) panels.push(['joint torques (N m)', tq, history.torques]);
  partSelect.style.display = !view.replay || anyTorque ? '' : 'none';
  panels.push(['feet normal force (N)', view.feet.map((f, i) => ({ label: f.name, index: i })), history.fz]);
  if (view.telemetry) {
    panels.push(['CoM and its reference (m)', ['x', 'x ref', 'y', 'y ref'].map((l, i) => ({ label: l, index: i })), history.com]);
    panels.push(['momentum error, joint-error norm', [{ label: '|H − H_d|', index: 0 }, { label: '|q − q_d| (rad)', index: 1 }], history.err]);
  }
  const w = W / panels.length;
  view.plotted = panels.map(([title, s, v], i) => ({ title, points: plotPanel(ctx, i * w, 0, w, H, title, s, v) }));
  partSelect.style.left = '140px';
  partSelect.style.top = '2px';
}

window.addEventListener('resize', resize);
resize();

let pending = null; // the newest frame not drawn yet
function apply() {
  const p = view.basePose;
  if (p) {
    base.position.set(p[0], p[1], p[2]);
    base.quaternion.set(p[3], p[4], p[5], p[6]);
  } else {
    base.position.set(0, 0, defaultRootHeight);
    base.quaternion.identity();
  }
  drawOverlays();
  if (!robot) return;
  for (const [name, q] of Object.entries(view.joints)) {
    const j = robot.joints[name];
    if (j) j.setJointValue(q);
  }
}

function onHello(hello) {
  names = hello.joints;
  partJoints = hello.part_joints || [names.map((_, k) => k)];
  view.base = hello.base;
  view.missing = hello.missing || [];
  view.feetNames = hello.feet || [];
  missingEl.textContent = view.missing.length ? 'missing:\n' + view.missing.map((m) => '  ' + m).join('\n') : '';
  partSelect.innerHTML = '';
  (hello.parts || ['all']).forEach((p, i) => {
    const o = document.createElement('option');
    o.value = i; o.textContent = p;
    if (/leg/.test(p) && partSelect.value === '') o.selected = true;
    partSelect.appendChild(o);
  });
  const legs = (hello.parts || []).findIndex((p) => /left_leg/.test(p));
  if (legs >= 0) partSelect.value = legs;
  if (hello.replay) startReplay(hello.replay);
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { view.connected = true; };
  ws.onclose = () => { view.connected = false; if (!view.replay) setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === 'string') {
      const hello = JSON.parse(ev.data);
      if (hello.kind === 'hello') onHello(hello);
      return;
    }
    if (!view.replay) pending = ev.data;
  };
}
connect();

// ---- frames (little-endian; controllers/wbc/src/view/frame.rs and docs/view.md) ---------
const HEADER = 52;
const text = new TextDecoder();
function decode(buf) {
  const d = new DataView(buf);
  if (buf.byteLength < HEADER || d.getUint32(0, true) !== 0x31564257 || d.getUint8(4) !== 1) return false;
  const n = d.getUint16(6, true);
  if (buf.byteLength < HEADER + 4 * n || n !== names.length) return false;
  const flags = d.getUint8(5);
  view.lost = (flags & 1) !== 0;
  view.baseEstimated = (flags & 4) !== 0;
  view.time = d.getFloat64(8, true);
  view.sent = d.getFloat64(16, true);
  const f = (k) => d.getFloat32(24 + 4 * k, true);
  view.basePose = (flags & 2) !== 0 ? [f(0), f(1), f(2), f(3), f(4), f(5), f(6)] : null;
  for (let k = 0; k < n; k++) view.joints[names[k]] = d.getFloat32(HEADER + 4 * k, true);
  // Sections: tag, length, payload; unknown tags are skipped, a section past the end ends it.
  view.feet = []; view.com = null; view.support = []; view.push = null; view.torques = {};
  let seenStatus = false, seenTelemetry = false;
  let at = HEADER + 4 * n;
  while (at + 3 <= buf.byteLength) {
    const tag = d.getUint8(at), len = d.getUint16(at + 1, true), p = at + 3;
    if (p + len > buf.byteLength) break;
    const g = (k) => d.getFloat32(p + 4 * k, true);
    const triple = (k) => [g(k), g(k + 1), g(k + 2)];
    if (tag === 1) {
      for (let k = 0; k < Math.min(n, len / 4); k++) view.torques[names[k]] = g(k);
    } else if (tag === 2) {
      for (let q = p, i = 0; q + 37 <= p + len; q += 37, i++) {
        const fl = d.getUint8(q);
        const h = (k) => d.getFloat32(q + 1 + 4 * k, true);
        view.feet.push({
          name: (view.feetNames && view.feetNames[i]) || `foot ${i}`,
          measured: (fl & 1) !== 0, contact: (fl & 2) !== 0,
          sole: [h(0), h(1), h(2)], force: [h(3), h(4), h(5)], cop: (fl & 4) !== 0 ? [h(6), h(7), h(8)] : null,
        });
      }
    } else if (tag === 3 && len >= 12) {
      view.com = triple(0);
    } else if (tag === 4) {
      for (let k = 0; 12 * (k + 1) <= len; k++) view.support.push(triple(3 * k));
    } else if (tag === 5 && len >= 24) {
      view.push = { at: triple(0), force: triple(3) };
    } else if (tag === 6 && len >= 25) {
      seenStatus = true;
      view.status = {
        time: d.getFloat64(p, true), ticksPerS: d.getFloat32(p + 8, true), late: d.getUint32(p + 12, true),
        trips: d.getUint32(p + 16, true), refused: d.getUint32(p + 20, true), running: d.getUint8(p + 24) !== 0,
        clients: text.decode(new Uint8Array(buf, p + 25, len - 25)).split(' ').filter((c) => c),
      };
    } else if (tag === 7 && len >= 4) {
      const count = d.getUint32(p, true), last = text.decode(new Uint8Array(buf, p + 4, len - 4));
      if (count !== view.events.count) {
        view.events.log.push(`t = ${view.time.toFixed(3)} s: ${last}`);
        if (view.events.log.length > 6) view.events.log.shift();
      }
      view.events.count = count; view.events.last = last;
    } else if (tag === 8 && len >= 32) {
      seenTelemetry = true;
      view.telemetry = { comRef: triple(0), com: triple(3), momentumError: g(6), jointError: g(7) };
    }
    at = p + len;
  }
  if (!seenStatus) view.status = null;
  if (!seenTelemetry) view.telemetry = null;
  view.frames++;
  record();
  return true;
}

function statusText() {
  const state = view.replay ? 'replay' : !view.connected ? 'not connected to the server' : view.lost ? 'ROBOT LOST' : 'live';
  let s = `${state}   t = ${Number.isFinite(view.time) ? view.time.toFixed(3) : '-'} s   frames ${view.frames}`;
  const st = view.status;
  if (st) {
    s += `\n${st.running ? 'real time' : 'lockstep'}   ${st.ticksPerS.toFixed(0)} ticks/s   late ticks ${st.late}` +
      `   trips ${st.trips}   refused ${st.refused}   clients ${st.clients.join(', ') || 'none'}`;
  }
  s += `\nbase: ${view.baseEstimated ? 'ESTIMATED, ' : ''}${view.base}`;
  return s;
}

// ---- replay of a stored run: every frame fetched once, played here ----------------------
async function startReplay(info) {
  const bytes = await (await fetch('/replay.bin')).arrayBuffer();
  const d = new DataView(bytes);
  const frames = [];
  for (let at = 0; at + 4 <= bytes.byteLength;) {
    const len = d.getUint32(at, true);
    if (at + 4 + len > bytes.byteLength) break;
    frames.push(bytes.slice(at + 4, at + 4 + len));
    at += 4 + len;
  }
  const times = frames.map((f) => new DataView(f).getFloat64(8, true));
  // The whole run's plots, once.
  history.cap = Infinity;
  for (const f of frames) decode(f); // each records its sample
  history.frozen = true;
  document.body.classList.add('replay');
  const r = (view.replay = { frames: frames.length, times, index: 0, playing: true, speed: 1, reachedEnd: false,
    duration: times.length ? times[times.length - 1] - times[0] : 0, source: info.source });
  const play = document.getElementById('play'), speed = document.getElementById('speed'), scrub = document.getElementById('scrub');
  const clock = document.getElementById('clock');
  scrub.max = Math.max(frames.length - 1, 0);
  let wall0 = performance.now(), t0 = times[0] || 0;
  const show = (k) => {
    r.index = Math.max(0, Math.min(frames.length - 1, k));
    pending = frames[r.index];
    scrub.value = r.index;
    clock.textContent = `${(times[r.index] - (times[0] || 0)).toFixed(3)} / ${r.duration.toFixed(3)} s`;
    if (r.index === frames.length - 1) r.reachedEnd = true;
  };
  const restart = () => { wall0 = performance.now(); t0 = times[r.index]; };
  view.seek = (k) => { show(k); restart(); };
  view.setPlaying = (on) => { r.playing = !!on; play.textContent = r.playing ? 'pause' : 'play'; restart(); };
  view.setSpeed = (x) => { r.speed = Number(x); speed.value = String(x); restart(); };
  play.onclick = () => view.setPlaying(!r.playing);
  speed.onchange = () => view.setSpeed(speed.value);
  scrub.oninput = () => view.seek(Number(scrub.value));
  window.addEventListener('keydown', (e) => { if (e.key === ' ') view.setPlaying(!r.playing); });
  r.advance = () => {
    if (!r.playing || frames.length === 0) return;
    const t = t0 + (performance.now() - wall0) / 1000 * r.speed;
    let k = r.index;
    while (k + 1 < frames.length && times[k + 1] <= t) k++;
    if (k !== r.index) show(k);
    if (k === frames.length - 1) view.setPlaying(false);
  };
  show(0);
}

// What the last drawing showed, and whether a frame changes it visibly: joints by more than
// 0.2 mrad (0.1 mm at the end of a 0.5 m limb), the base by 0.1 mm or 0.2 mrad, an overlay by
// a millimetre or half a newton.
const shown = { joints: {}, base: '', overlays: '' };
const round = (x, q) => (x === null || x === undefined ? 'x' : Math.round(x / q));
function overlaySignature() {
  const mm = (p) => (p ? p.map((x) => round(x, 1e-3)).join(',') : 'x');
  return [view.overlays, mm(view.com), view.support.map(mm).join(';'), view.push ? mm(view.push.at) + mm(view.push.force) : '',
    view.feet.map((f) => `${f.contact}${mm(f.cop)}${f.force.map((x) => round(x, 0.5)).join(',')}`).join(';')].join('|');
}
function visiblyChanged() {
  for (const [n, q] of Object.entries(view.joints)) {
    const d = shown.joints[n];
    if (d === undefined || Math.abs(d - q) > 2e-4) return true;
  }
  const b = view.basePose ? view.basePose.map((x, i) => round(x, i < 3 ? 1e-4 : 1e-4)).join(',') : 'none';
  return b !== shown.base || overlaySignature() !== shown.overlays;
}
function remember() {
  Object.assign(shown.joints, view.joints);
  shown.base = view.basePose ? view.basePose.map((x, i) => round(x, i < 3 ? 1e-4 : 1e-4)).join(',') : 'none';
  shown.overlays = overlaySignature();
}

let plotsAt = 0;
function tick() {
  requestAnimationFrame(tick);
  if (view.replay && view.replay.advance) view.replay.advance();
  let fresh = false;
  if (pending) {
    const f = pending;
    pending = null;
    fresh = decode(f);
    if (fresh) {
      apply();
      if (visiblyChanged()) dirty = true;
    }
  }
  view.drawn++;
  if (dirty) {
    dirty = false;
    renderer.render(scene, camera);
    view.rendered++;
    remember();
    // The latency: from the server's send to the end of the drawing that shows the frame.
    if (fresh && !view.replay) {
      if (view.latencies.length >= 1000) view.latencies.shift();
      view.latencies.push(Date.now() - view.sent);
    }
  }
  // The plots: at most 20 times a second (a replay's whole run, on each frame shown).
  const now = performance.now();
  if (fresh && (view.replay || now - plotsAt > 50)) {
    plotsAt = now;
    drawPlots();
  }
  statusEl.textContent = statusText();
  statusEl.style.color = view.lost ? '#ff6b6b' : '';
  eventsEl.textContent = view.events.count ? `safety events: ${view.events.count}\n${view.events.log.join('\n')}` : '';
}
tick();
