// The viewer of hyperskin's HTML report. hyperskin writes one self-contained page: this script (bundled with three.js
// by build.mjs) and the data of one fit in a <script type="application/json" id="hyperskin-data"> element. It shows
// the input and the rig's reconstruction playing side by side (or overlaid), colours for the error and for the
// handles' influence, the handles' positions, plots and a summary. Nothing is loaded from the network.
//
// For tests and scripts, window.hyperskin = { ready, frames, poseNames, diagonal, setFrame(p), reconstruction(p),
// input(p), error(p), errorStep, render() }: positions as N × 3 Float32Arrays, errors as N.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';

const timing = { scriptStarted: performance.now() };

// ---- The data.

function base64ToBytes(text) {
  const binary = atob(text);
  const bytes = new Uint8Array(binary.length);
  for (let k = 0; k < binary.length; ++k) bytes[k] = binary.charCodeAt(k);
  return bytes;
}
function typed(Type, text) {
  const bytes = base64ToBytes(text);
  return new Type(bytes.buffer, bytes.byteOffset, bytes.byteLength / Type.BYTES_PER_ELEMENT);
}

const data = JSON.parse(document.getElementById('hyperskin-data').textContent);
const N = data.vertices, P = data.poses, H = data.handles, M = data.influences;
const rest = typed(Float32Array, data.rest);                  // N × 3, the rest positions the rig skins
const faces = typed(Uint32Array, data.faces);                 // F × 3
const inputQ = typed(Uint16Array, data.input);                // P × N × 3, quantised over the animation's box
const influenceIndex = typed(Uint16Array, data.weight_index); // N × M handle indices
const influenceWeight = typed(Float32Array, data.weight_value); // N × M weights (0 in unused slots)
const transforms = typed(Float32Array, data.transforms);      // P × H × 12, row-major 3 × 4
const errorsQ = typed(Uint16Array, data.errors);              // P × N, quantised up to error_max
const centres = typed(Float32Array, data.centres);            // H × 3, the handles' weighted centroids at rest
const vertexRms = typed(Float32Array, data.vertex_rms);       // N, each vertex's RMS error over the poses

function input(p) {
  const out = new Float32Array(3 * N);
  for (let i = 0; i < 3 * N; ++i) {
    const c = i % 3;
    out[i] = data.input_min[c] + inputQ[3 * N * p + i] * data.input_step[c];
  }
  return out;
}

// Linear blend skinning, as hyperskin::skin: v' = Σ_j W(i,j) T_{p,j} [v; 1].
function reconstruction(p) {
  const out = new Float32Array(3 * N);
  const t = transforms.subarray(12 * H * p, 12 * H * (p + 1));
  for (let i = 0; i < N; ++i) {
    const x = rest[3 * i], y = rest[3 * i + 1], z = rest[3 * i + 2];
    let a = 0, b = 0, c = 0;
    for (let k = 0; k < M; ++k) {
      const w = influenceWeight[M * i + k];
      if (w === 0) continue;
      const o = 12 * influenceIndex[M * i + k];
      a += w * (t[o] * x + t[o + 1] * y + t[o + 2] * z + t[o + 3]);
      b += w * (t[o + 4] * x + t[o + 5] * y + t[o + 6] * z + t[o + 7]);
      c += w * (t[o + 8] * x + t[o + 9] * y + t[o + 10] * z + t[o + 11]);
    }
    out[3 * i] = a, out[3 * i + 1] = b, out[3 * i + 2] = c;
  }
  return out;
}

function errorOf(p, i) { return errorsQ[N * p + i] * data.error_step; }
timing.decoded = performance.now();
const maxError = new Float32Array(N);
{
  const largest = new Uint16Array(N);
  for (let p = 0; p < P; ++p) {
    const e = errorsQ.subarray(N * p, N * (p + 1));
    for (let i = 0; i < N; ++i) if (e[i] > largest[i]) largest[i] = e[i];
  }
  for (let i = 0; i < N; ++i) maxError[i] = largest[i] * data.error_step;
}

// ---- Colours.

// A perceptually even dark-blue → yellow ramp (viridis, 5 stops).
const RAMP = [[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551], [0.369, 0.789, 0.383],
              [0.993, 0.906, 0.144]];
function ramp(s) {
  s = Math.min(1, Math.max(0, s)) * (RAMP.length - 1);
  const k = Math.min(RAMP.length - 2, Math.floor(s)), f = s - k;
  return RAMP[k].map((v, c) => v + f * (RAMP[k + 1][c] - v));
}
const handleColour = [];
for (let j = 0; j < H; ++j) {
  const c = new THREE.Color().setHSL((j * 0.618034) % 1, 0.7, 0.55);
  handleColour.push([c.r, c.g, c.b]);
}

// ---- The scene: the input and the reconstruction, side by side or overlaid.

const canvas = document.getElementById('view');
timing.prepared = performance.now();
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f2);
const sky = new THREE.HemisphereLight(0xffffff, 0x888880, 2.2);  // lit from the up axis (frameView)
scene.add(sky);
const sun = new THREE.DirectionalLight(0xffffff, 1.2);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(35, 1, 1e-3, 1e3);
let controls = new OrbitControls(camera, canvas);

const diagonal = data.diagonal;
// The box of the input over all its frames. With the chosen axis up (y by default: OBJ's and glTF's convention; the
// "up" menu picks z or x), the camera looks along the box's thinner horizontal axis (a walking animal from the
// side), at the box's centre; side by side, the two copies sit apart along the other horizontal axis by the box's
// length there, and a margin.
const low = new THREE.Vector3(...data.input_min), high = new THREE.Vector3(...data.input_max);
const centre = low.clone().add(high).multiplyScalar(0.5);
const extent = high.clone().sub(low);
const AXES = ['x', 'y', 'z'];
const unit = (a) => new THREE.Vector3(a === 'x' ? 1 : 0, a === 'y' ? 1 : 0, a === 'z' ? 1 : 0);
const view = {};  // up, forward (from the camera), right (the screen's), width, height, depth, spacing
function orient(upAxis) {
  const [a, b] = AXES.filter((c) => c !== upAxis);
  const [thin, wide] = extent[a] <= extent[b] ? [a, b] : [b, a];
  view.up = unit(upAxis);
  view.forward = unit(thin).negate();
  view.right = view.forward.clone().cross(view.up);
  view.width = extent[wide], view.height = extent[upAxis], view.depth = extent[thin];
  view.spacing = 0.5 * view.width + 0.1 * Math.max(extent.length(), diagonal);  // each copy's offset from the centre
}
orient('y');
const reach = 3 * Math.max(extent.length(), diagonal);
const offsetOf = (side, which) => view.right.clone().multiplyScalar(side ? which * view.spacing : 0);

function makeMesh(colour) {
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * N), 3));
  geometry.setAttribute('color', new THREE.BufferAttribute(new Float32Array(3 * N).fill(0.8), 3));
  if (faces.length > 0) geometry.setIndex(new THREE.BufferAttribute(faces, 1));
  const material = faces.length > 0
    ? new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.8, side: THREE.DoubleSide })
    : new THREE.PointsMaterial({ vertexColors: true, size: diagonal / 200 });
  const mesh = faces.length > 0 ? new THREE.Mesh(geometry, material) : new THREE.Points(geometry, material);
  mesh.userData.base = colour;
  scene.add(mesh);
  return mesh;
}
const inputMesh = makeMesh([0.72, 0.72, 0.75]);
const rigMesh = makeMesh([0.8, 0.7, 0.6]);
const joints = new THREE.InstancedMesh(new THREE.SphereGeometry(reach / 200, 12, 8),
                                       new THREE.MeshBasicMaterial({ color: 0xd03030, depthTest: false }), H);
joints.renderOrder = 1;  // drawn over the meshes
scene.add(joints);

camera.near = reach / 1000;
camera.far = reach * 100;
/// Places the camera in front of the box, a little above, far enough that both copies fit the view's width and
/// height; the orbit turns about the up axis.
function frameView() {
  const halfWidth = 0.5 * view.width + view.spacing, halfHeight = 0.5 * Math.max(view.height, 1e-9 * diagonal);
  const tanV = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)), tanH = tanV * camera.aspect;
  const distance = 1.1 * Math.max(halfWidth / tanH, halfHeight / tanV) + 0.5 * view.depth;
  camera.up.copy(view.up);
  sky.position.copy(view.up);
  sun.position.copy(view.up).multiplyScalar(2).addScaledVector(view.forward, -3).add(view.right);  // above, behind the camera
  camera.position.copy(centre).addScaledVector(view.forward, -distance).addScaledVector(view.up, 0.15 * distance);
  controls.dispose();  // OrbitControls takes the camera's up when it is made
  controls = new OrbitControls(camera, canvas);
  controls.addEventListener('change', render);
  controls.target.copy(centre);
  controls.update();
}

// ---- The controls.

const ui = {
  frame: document.getElementById('frame'),
  frameLabel: document.getElementById('frame-label'),
  play: document.getElementById('play'),
  layout: document.getElementById('layout'),
  colour: document.getElementById('colour'),
  handle: document.getElementById('handle'),
  joints: document.getElementById('show-joints'),
  up: document.getElementById('up'),
};
ui.frame.max = P - 1;
ui.joints.checked = data.rigid;  // an affine rig's centroids gather near the middle: shown when asked for
for (let j = 0; j < H; ++j) ui.handle.add(new Option('handle ' + j, j));

let frame = 0, playing = true;
function setFrame(p) {
  frame = Math.max(0, Math.min(P - 1, p | 0));
  ui.frame.value = frame;
  ui.frameLabel.textContent = (data.pose_names[frame] || frame) + '  (' + (frame + 1) + ' / ' + P + ')';
  update();
}

function colours(mesh, which) {
  const colour = mesh.geometry.getAttribute('color');
  const mode = ui.colour.value, scale = data.error_scale > 0 ? data.error_scale : 1;
  for (let i = 0; i < N; ++i) {
    let c = mesh.userData.base;
    if (mode === 'error') c = ramp(errorOf(frame, i) / scale);
    else if (mode === 'max-error') c = ramp(maxError[i] / scale);
    else if (mode === 'handles' || mode === 'handle') {
      const chosen = Number(ui.handle.value);
      c = [0, 0, 0];
      for (let k = 0; k < M; ++k) {
        const w = influenceWeight[M * i + k], j = influenceIndex[M * i + k];
        if (mode === 'handles') for (let q = 0; q < 3; ++q) c[q] += w * handleColour[j][q];
        else if (j === chosen) c = ramp(w);
      }
      if (mode === 'handle' && c[0] === 0 && c[1] === 0 && c[2] === 0) c = ramp(0);
    }
    colour.setXYZ(i, c[0], c[1], c[2]);
  }
  colour.needsUpdate = true;
}

function place(mesh, positions, offset) {
  const attribute = mesh.geometry.getAttribute('position');
  for (let i = 0; i < N; ++i)
    attribute.setXYZ(i, positions[3 * i] + offset.x, positions[3 * i + 1] + offset.y, positions[3 * i + 2] + offset.z);
  attribute.needsUpdate = true;
  if (faces.length > 0) mesh.geometry.computeVertexNormals();
  mesh.geometry.computeBoundingSphere();
}

function update() {
  const side = ui.layout.value === 'side';
  const rigged = reconstruction(frame);
  place(inputMesh, input(frame), offsetOf(side, -1));
  place(rigMesh, rigged, offsetOf(side, 1));
  inputMesh.material.wireframe = !side;
  inputMesh.material.transparent = !side;
  inputMesh.material.opacity = side ? 1 : 0.35;
  colours(inputMesh);
  colours(rigMesh);
  // The handles: a rigid rig's joints (each handle's weighted centroid at rest, carried by its transform); for an
  // affine rig, whose transforms carry points away from the mesh, each handle's weighted centroid in this frame.
  const m = new THREE.Matrix4(), t = transforms.subarray(12 * H * frame), shift = offsetOf(side, 1);
  const at = new Float64Array(3 * H), total = new Float64Array(H);
  if (!data.rigid) {
    for (let i = 0; i < N; ++i)
      for (let k = 0; k < M; ++k) {
        const w = influenceWeight[M * i + k], j = influenceIndex[M * i + k];
        for (let c = 0; c < 3; ++c) at[3 * j + c] += w * rigged[3 * i + c];
        total[j] += w;
      }
  }
  for (let j = 0; j < H; ++j) {
    const o = 12 * j, x = centres[3 * j], y = centres[3 * j + 1], z = centres[3 * j + 2];
    if (data.rigid)
      m.makeTranslation(t[o] * x + t[o + 1] * y + t[o + 2] * z + t[o + 3] + shift.x,
                        t[o + 4] * x + t[o + 5] * y + t[o + 6] * z + t[o + 7] + shift.y,
                        t[o + 8] * x + t[o + 9] * y + t[o + 10] * z + t[o + 11] + shift.z);
    else {
      const s = total[j] > 0 ? 1 / total[j] : 0;
      m.makeTranslation(at[3 * j] * s + shift.x, at[3 * j + 1] * s + shift.y, at[3 * j + 2] * s + shift.z);
    }
    joints.setMatrixAt(j, m);
  }
  joints.instanceMatrix.needsUpdate = true;
  joints.visible = ui.joints.checked;
  ui.handle.style.display = ui.colour.value === 'handle' ? '' : 'none';
  legend();
  marker();
  render();
}

let framed = false;
function resize() {
  const { clientWidth: w, clientHeight: h } = canvas;
  if (canvas.width !== Math.floor(w * renderer.getPixelRatio()) || canvas.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    if (!framed) frameView(), framed = true;  // once: later the user's own view stays
  }
}
function render() {
  resize();
  renderer.render(scene, camera);
}

ui.frame.addEventListener('input', () => { playing = false; ui.play.textContent = '▶ play'; setFrame(Number(ui.frame.value)); });
ui.play.addEventListener('click', () => { playing = !playing; ui.play.textContent = playing ? '❚❚ pause' : '▶ play'; });
for (const e of [ui.layout, ui.colour, ui.handle, ui.joints]) e.addEventListener('change', update);
window.addEventListener('resize', render);
ui.up.addEventListener('change', () => { orient(ui.up.value); frameView(); update(); });

// ---- The legend and the plots (2D canvases).

/// A 2D canvas drawn in CSS pixels at the screen's resolution: { g, w, h }.
function prepare(box) {
  const ratio = window.devicePixelRatio || 1, w = box.clientWidth || 320, h = box.clientHeight || 110;
  if (box.width !== Math.round(w * ratio)) box.width = Math.round(w * ratio), box.height = Math.round(h * ratio);
  const g = box.getContext('2d');
  g.setTransform(ratio, 0, 0, ratio, 0, 0);
  g.clearRect(0, 0, w, h);
  g.font = '10px system-ui, sans-serif';
  return { g, w, h };
}

function formatLength(v) { return v === 0 ? '0' : Math.abs(v) >= 1e3 || Math.abs(v) < 1e-3 ? v.toExponential(2) : v.toPrecision(3); }

/// The colour ramp across the legend, and the pen set for its labels.
function rampBar(g, w) {
  for (let x = 0; x < w; ++x) {
    const c = ramp(x / (w - 1));
    g.fillStyle = `rgb(${255 * c[0]},${255 * c[1]},${255 * c[2]})`;
    g.fillRect(x, 0, 1, 18);
  }
  g.fillStyle = '#222';
  g.font = '11px system-ui, sans-serif';
}

function legend() {
  const { g, w } = prepare(document.getElementById('legend'));
  const mode = ui.colour.value;
  const title = document.getElementById('legend-title');
  if (mode === 'error' || mode === 'max-error') {
    title.textContent = (mode === 'error' ? 'error in this frame' : 'largest error over the frames') +
      ' (input units · % of the diagonal)';
    rampBar(g, w);
    const scale = data.error_scale;
    for (let k = 0; k <= 2; ++k) {
      const v = scale * k / 2;
      g.textAlign = k === 0 ? 'left' : k === 2 ? 'right' : 'center';
      g.fillText((k === 2 && data.error_max > scale ? '≥ ' : '') + formatLength(v) + ' · ' +
                 (100 * v / diagonal).toPrecision(2) + ' %', (w - 1) * k / 2, 32);
    }
    g.textAlign = 'left';
  } else if (mode === 'handles') {
    title.textContent = 'each handle\'s colour, blended by the weights';
    const n = Math.min(H, 32);
    for (let j = 0; j < n; ++j) {
      const c = handleColour[j];
      g.fillStyle = `rgb(${255 * c[0]},${255 * c[1]},${255 * c[2]})`;
      g.fillRect(j * w / n, 0, w / n - 1, 18);
    }
  } else if (mode === 'handle') {
    title.textContent = 'the weights of handle ' + ui.handle.value;
    rampBar(g, w);
    g.fillText('0', 0, 32);
    g.textAlign = 'right';
    g.fillText('1', w - 1, 32);
    g.textAlign = 'left';
  } else {
    title.textContent = 'left: the input; right: the rig\'s reconstruction';
  }
}

/// A line plot of values (log scale if asked), with the current index marked.
function plot(id, values, { log = false, mark = -1, label = '' } = {}) {
  const box = document.getElementById(id);
  if (!box) return;
  const { g, w, h } = prepare(box), pad = 56;
  g.fillStyle = '#222';
  g.fillText(label, pad, 10);
  if (!values || values.length === 0) { g.fillText('(none)', pad, h / 2); return; }
  const f = (v) => (log ? Math.log10(Math.max(v, 1e-12)) : v);
  const ys = values.map(f), lo = ys.reduce((a, b) => Math.min(a, b)), hi = ys.reduce((a, b) => Math.max(a, b));
  const span = hi - lo || 1;
  g.strokeStyle = '#2a6fb0';
  g.beginPath();
  ys.forEach((y, k) => {
    const x = pad + (w - pad - 4) * (values.length > 1 ? k / (values.length - 1) : 0.5);
    const py = h - 14 - (h - 30) * (y - lo) / span;
    k === 0 ? g.moveTo(x, py) : g.lineTo(x, py);
  });
  g.stroke();
  g.fillStyle = '#555';
  // Enough digits that the two ends differ (a refinement that gains 0.1 % still shows it).
  const top = log ? 10 ** hi : hi, bottom = log ? 10 ** lo : lo;
  const digits = Math.min(8, Math.max(3, 2 + Math.ceil(-Math.log10(Math.abs(top - bottom) / Math.max(Math.abs(top), 1e-300) || 1))));
  const axis = (v) => (v === 0 ? '0' : Math.abs(v) >= 1e4 || Math.abs(v) < 1e-3 ? v.toExponential(digits - 1) : v.toPrecision(digits));
  g.fillText(axis(top), 0, 22);
  g.fillText(axis(bottom), 0, h - 14);
  if (mark >= 0 && values.length > 1) {
    g.strokeStyle = '#d03030';
    const x = pad + (w - pad - 4) * mark / (values.length - 1);
    g.beginPath(); g.moveTo(x, 14); g.lineTo(x, h - 12); g.stroke();
  }
}

function histogram(id, values, label) {
  const { g, w, h } = prepare(document.getElementById(id)), bins = 40, pad = 56;
  const hi = values.reduce((a, b) => Math.max(a, b), 0) || 1, counts = new Array(bins).fill(0);
  for (const v of values) counts[Math.min(bins - 1, Math.floor(bins * v / hi))]++;
  const top = Math.max(...counts);
  g.fillStyle = '#222';
  g.fillText(label, pad, 10);
  g.fillStyle = '#2a6fb0';
  counts.forEach((c, k) => g.fillRect(pad + k * (w - pad - 4) / bins, h - 14 - (h - 30) * c / top,
                                      (w - pad - 4) / bins - 1, (h - 30) * c / top));
  g.fillStyle = '#555';
  g.fillText(String(top), 0, 22);
  g.fillText('0', pad, h - 2);
  g.textAlign = 'right';
  g.fillText(formatLength(hi), w - 4, h - 2);
  g.textAlign = 'left';
}

function marker() { plot('plot-poses', data.pose_e_rms, { mark: frame, label: 'E_RMS of each pose' }); }

timing.scene = performance.now();
plot('plot-flat', data.flat_history, { log: true, label: 'Step 2: E_RMS per iteration' });
plot('plot-refine', data.refine_history, { log: true, label: 'refinement: error per pass' });
histogram('plot-vertices', Array.from(vertexRms), 'vertices by their RMS error over the poses (input units)');

// The summary table.
const summary = document.getElementById('summary');
for (const [k, v] of data.summary) {
  const row = summary.insertRow();
  row.insertCell().textContent = k;
  row.insertCell().textContent = v;
}
const warnings = document.getElementById('warnings');
for (const w of data.warnings) {
  const li = document.createElement('li');
  li.textContent = w;
  warnings.appendChild(li);
}

// ---- Play.

let last = 0;
function tick(now) {
  if (playing && now - last > 1000 / Math.min(30, data.frames_per_second || 24)) {
    last = now;
    setFrame((frame + 1) % P);
  }
  requestAnimationFrame(tick);
}
timing.plots = performance.now();
setFrame(0);
timing.ready = performance.now();
requestAnimationFrame(tick);

window.hyperskin = {
  ready: true,
  frames: P,
  setFrame: (p) => { playing = false; ui.play.textContent = '▶ play'; setFrame(p); },
  poseNames: data.pose_names,
  diagonal,
  reconstruction,
  input,
  error: (p) => Float32Array.from({ length: N }, (_, i) => errorOf(p, i)),
  errorStep: data.error_step,
  render,
  // Milliseconds since the navigation started: when this script started, had decoded the data, ..., had drawn the
  // first frame (ready).
  timing,
};
