// wbc view's page: the robot's URDF drawn with three.js and urdf-loader, posed from the
// binary frames the server pushes over a WebSocket (format: docs/view.md). It never polls.
// What it drew is in `window.wbcView`, for people and for the browser tests.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import URDFLoader from '/vendor/urdf-loader/src/URDFLoader.js';

const view = (window.wbcView = {
  frames: 0,        // state frames received
  drawn: 0,         // animation frames drawn
  robotLoaded: false,
  connected: false,
  lost: false,
  time: NaN,        // robot time of the last frame (s)
  joints: {},       // the last frame's joint positions (rad), by name
  base: 'none',     // where the base pose comes from
  basePose: null,   // the last frame's base pose (position, quaternion x y z w), if any
  latencies: [],    // wall-clock send → draw (ms), the last 1000
});

const status = document.getElementById('status');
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
// Without a base pose the root is drawn at the height the iCub stands at.
const defaultRootHeight = 0.6;
base.position.set(0, 0, defaultRootHeight);

// The meshes load after the URDF: `meshesLoaded` once the last of them has.
const manager = new THREE.LoadingManager();
manager.onLoad = () => { view.meshesLoaded = true; view.loadedMs = performance.now(); };
view.meshesLoaded = false;
const loader = new URDFLoader(manager);
loader.packages = { iCub: '/pkg/iCub' };
loader.load('/robot.urdf', (r) => {
  robot = r;
  base.add(robot);
  view.robotLoaded = true;
  apply();
});

// Where a link's origin is drawn, in CSS pixels from the page's top left (null: unknown).
view.screenOf = (link) => {
  const l = robot && robot.links[link];
  if (!l) return null;
  const p = new THREE.Vector3();
  l.getWorldPosition(p);
  p.project(camera);
  const r = renderer.domElement.getBoundingClientRect();
  return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
};

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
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
  if (!robot) return;
  for (const [name, q] of Object.entries(view.joints)) {
    const j = robot.joints[name];
    if (j) j.setJointValue(q);
  }
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { view.connected = true; };
  ws.onclose = () => { view.connected = false; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === 'string') {
      const hello = JSON.parse(ev.data);
      if (hello.kind === 'hello') { names = hello.joints; view.base = hello.base; }
      return;
    }
    pending = ev.data;
  };
}
connect();

// A frame (little-endian; controllers/wbc/src/view/frame.rs): u32 magic "WBV1", u8 kind
// (1 state), u8 flags (bit 0: robot lost; bit 1: base pose valid), u16 joint count n, f64 robot
// time, f64 wall-clock send time (ms since the epoch), 7 f32 base pose (position, quaternion
// x y z w), then n f32 joint positions (rad) in the hello's order.
const HEADER = 52;
function decode(buf) {
  const d = new DataView(buf);
  if (buf.byteLength < HEADER || d.getUint32(0, true) !== 0x31564257 || d.getUint8(4) !== 1) return false;
  const n = d.getUint16(6, true);
  if (buf.byteLength !== HEADER + 4 * n || n !== names.length) return false;
  const flags = d.getUint8(5);
  view.lost = (flags & 1) !== 0;
  view.time = d.getFloat64(8, true);
  view.sent = d.getFloat64(16, true);
  const f = (k) => d.getFloat32(24 + 4 * k, true);
  view.basePose = (flags & 2) !== 0 ? [f(0), f(1), f(2), f(3), f(4), f(5), f(6)] : null;
  for (let k = 0; k < n; k++) view.joints[names[k]] = d.getFloat32(HEADER + 4 * k, true);
  view.frames++;
  return true;
}

function tick() {
  requestAnimationFrame(tick);
  let fresh = false;
  if (pending) {
    const f = pending;
    pending = null;
    fresh = decode(f);
    if (fresh) apply();
  }
  renderer.render(scene, camera);
  view.drawn++;
  // The latency: from the server's send to the end of the drawing that shows the frame.
  if (fresh) {
    if (view.latencies.length >= 1000) view.latencies.shift();
    view.latencies.push(Date.now() - view.sent);
  }
  const state = !view.connected ? 'not connected to the server' : view.lost ? 'robot lost' : 'live';
  status.textContent = `${state}   t = ${Number.isFinite(view.time) ? view.time.toFixed(3) : '-'} s   ` +
    `frames ${view.frames}   base: ${view.base}`;
}
tick();
