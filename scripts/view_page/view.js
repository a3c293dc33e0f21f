// Draws view.json (foxglove.FrameTransforms, foxglove.SceneUpdate per topic, a foxglove.CompressedImage)
// as a Foxglove 3D panel and Image panel would: every entity placed through its frame in the transform
// tree rooted at the display frame, its primitives in three.js, its texts as labels that face the
// viewer at a fixed pixel size. The last console line says what was drawn; screenshot_view.py reads it.
import * as THREE from "./three.module.min.js";

const PREFIX = "autochem-view:";
const NOT_DRAWN = ["arrows", "triangles", "models"]; // the viz service publishes none of these

function fail(message) {
  document.getElementById("error").textContent = message;
  console.log(`${PREFIX} error: ${message}`);
}

function matrix(position, orientation) {
  const q = orientation ?? { x: 0, y: 0, z: 0, w: 1 };
  return new THREE.Matrix4().compose(new THREE.Vector3(position.x, position.y, position.z),
    new THREE.Quaternion(q.x, q.y, q.z, q.w), new THREE.Vector3(1, 1, 1));
}

// T_root_frame through the latest transform of each child frame, or null when the chain does not
// reach the root (a frame nobody published, or a cycle)
function framePose(frame, byChild, root) {
  const T = new THREE.Matrix4();
  const seen = new Set();
  while (frame !== root) {
    const tr = byChild.get(frame);
    if (tr === undefined || seen.has(frame)) return null;
    seen.add(frame);
    T.premultiply(matrix(tr.translation, tr.rotation));
    frame = tr.parent_frame_id;
  }
  return T;
}

function material(c) {
  const transparent = c.a < 1; // Foxglove's colours are sRGB, as CSS's are
  return new THREE.MeshLambertMaterial({ color: new THREE.Color().setRGB(c.r, c.g, c.b, THREE.SRGBColorSpace), opacity: c.a, transparent,
    depthWrite: !transparent });
}

const unitBox = new THREE.BoxGeometry(1, 1, 1);
const unitSphere = new THREE.SphereGeometry(0.5, 24, 16);
const unitCylinders = new Map(); // "bottom,top" -> a unit cylinder along z (three's own is along y)
function unitCylinder(bottomScale, topScale) {
  const key = `${bottomScale},${topScale}`;
  if (!unitCylinders.has(key)) {
    unitCylinders.set(key, new THREE.CylinderGeometry(0.5 * topScale, 0.5 * bottomScale, 1, 32).rotateX(Math.PI / 2));
  }
  return unitCylinders.get(key);
}

function mesh(geometry, color, T, size) {
  const m = new THREE.Mesh(geometry, material(color));
  m.matrixAutoUpdate = false;
  m.matrix.copy(T).multiply(new THREE.Matrix4().makeScale(size.x, size.y, size.z));
  return m;
}

// a line's segments as thin cylinders: WebGL draws GL lines 1 px wide whatever the thickness asked,
// so a scale-invariant thickness (px) is turned into metres at the segment's distance from the camera
function lineMeshes(line, T, camera, heightPx) {
  const pts = line.points.map((p) => new THREE.Vector3(p.x, p.y, p.z).applyMatrix4(T));
  const pairs = [];
  if (line.indices && line.indices.length) {
    const idx = line.indices;
    if (line.type === 2) for (let i = 0; i + 1 < idx.length; i += 2) pairs.push([idx[i], idx[i + 1]]);
    else for (let i = 0; i + 1 < idx.length; i++) pairs.push([idx[i], idx[i + 1]]);
    if (line.type === 1 && idx.length > 2) pairs.push([idx[idx.length - 1], idx[0]]);
  } else if (line.type === 2) {
    for (let i = 0; i + 1 < pts.length; i += 2) pairs.push([i, i + 1]);
  } else {
    for (let i = 0; i + 1 < pts.length; i++) pairs.push([i, i + 1]);
    if (line.type === 1 && pts.length > 2) pairs.push([pts.length - 1, 0]);
  }
  const perPx = (d) => (2 * d * Math.tan(THREE.MathUtils.degToRad(camera.fov / 2))) / heightPx;
  const zAxis = new THREE.Vector3(0, 0, 1);
  return pairs.map(([i, j]) => {
    const a = pts[i], b = pts[j];
    const mid = a.clone().add(b).multiplyScalar(0.5);
    const along = b.clone().sub(a);
    const width = line.scale_invariant ? line.thickness * perPx(mid.distanceTo(camera.position)) : line.thickness;
    const color = line.colors && line.colors.length > i ? line.colors[i] : line.color;
    const R = new THREE.Matrix4().makeRotationFromQuaternion(
      new THREE.Quaternion().setFromUnitVectors(zAxis, along.clone().normalize()));
    const Tseg = new THREE.Matrix4().makeTranslation(mid.x, mid.y, mid.z).multiply(R);
    return mesh(unitCylinder(1, 1), color, Tseg, { x: width, y: width, z: along.length() });
  });
}

function cssColor(c) {
  return `rgba(${Math.round(c.r * 255)}, ${Math.round(c.g * 255)}, ${Math.round(c.b * 255)}, ${c.a})`;
}

async function showImage(image, size) {
  const photo = document.getElementById("photo");
  const panel = document.getElementById("image");
  if (!image) {
    panel.style.display = "none";
    return;
  }
  photo.src = `data:image/${image.message.format};base64,${image.message.data}`;
  await photo.decode();
  document.getElementById("image-title").textContent =
    `${image.topic} (${image.message.format}, ${photo.naturalWidth}×${photo.naturalHeight})`;
  const bodyHeight = size[1] - document.querySelector(".bar").offsetHeight;
  const width = Math.min(size[0] * 0.45, (bodyHeight * photo.naturalWidth) / photo.naturalHeight);
  panel.style.width = `${Math.round(width)}px`;
}

async function main() {
  const response = await fetch("view.json");
  if (!response.ok) throw new Error(`view.json: HTTP ${response.status}`);
  const view = await response.json();
  // the page's size is the screenshot's: headless Chromium lays the page out in a smaller viewport
  // than the window it captures, so the window's size at load time is not the picture's
  const size = view.size ?? [window.innerWidth, window.innerHeight];
  const panels = document.getElementById("panels");
  panels.style.width = `${size[0]}px`;
  panels.style.height = `${size[1]}px`;
  await showImage(view.image, size);

  const body = document.getElementById("scene-body");
  const w = body.clientWidth, h = body.clientHeight;
  const renderer = new THREE.WebGLRenderer({ canvas: document.getElementById("canvas"), antialias: true,
    preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(w, h);
  renderer.setClearColor(0x15151a);

  const cam = view.camera;
  const camera = new THREE.PerspectiveCamera(cam.fov_deg, w / h, 0.01, 50);
  camera.up.set(0, 0, 1); // the display frame is z-up, as in Foxglove
  camera.position.set(...cam.eye);
  camera.lookAt(new THREE.Vector3(...cam.target));
  camera.updateMatrixWorld();

  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444450, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.4);
  sun.position.set(1.5, -1, 3);
  scene.add(sun);
  // the 3D panel's default grid layer: in the display frame's xy plane, here 0.1 m cells over 2 m
  const grid = new THREE.GridHelper(2, 20, 0x5a5a66, 0x3a3a44);
  grid.rotateX(Math.PI / 2);
  scene.add(grid);

  const byChild = new Map(view.tf.transforms.map((t) => [t.child_frame_id, t]));
  const labels = document.getElementById("labels");
  let drawn = 0, unplaced = 0, labelled = 0;
  const skipped = new Set();
  for (const [topic, update] of Object.entries(view.scenes)) {
    for (const e of update.entities) {
      const Tf = framePose(e.frame_id, byChild, view.root_frame);
      if (Tf === null) {
        unplaced += 1;
        continue;
      }
      drawn += 1;
      for (const kind of NOT_DRAWN) if (e[kind] && e[kind].length) skipped.add(`${topic} ${kind}`);
      const at = (p) => Tf.clone().multiply(matrix(p.pose.position, p.pose.orientation));
      for (const c of e.cubes) scene.add(mesh(unitBox, c.color, at(c), c.size));
      for (const s of e.spheres) scene.add(mesh(unitSphere, s.color, at(s), s.size));
      for (const c of e.cylinders) scene.add(mesh(unitCylinder(c.bottom_scale, c.top_scale), c.color, at(c), c.size));
      for (const l of e.lines) for (const m of lineMeshes(l, at(l), camera, h)) scene.add(m);
      for (const t of e.texts) {
        const p = new THREE.Vector3().setFromMatrixPosition(at(t)).project(camera);
        if (p.z > 1 || Math.abs(p.x) > 1 || Math.abs(p.y) > 1) continue; // behind the camera or off the canvas
        const div = document.createElement("div");
        div.className = "label";
        div.textContent = t.text;
        div.style.color = cssColor(t.color);
        div.style.fontSize = `${t.font_size}px`;
        div.style.left = `${((p.x + 1) / 2) * w}px`;
        div.style.top = `${((1 - p.y) / 2) * h}px`;
        labels.appendChild(div);
        labelled += 1;
      }
    }
  }
  renderer.render(scene, camera);
  const summary = `${drawn} entities (${unplaced} without a frame), ${byChild.size} frames, ${labelled} labels`;
  document.getElementById("scene-title").textContent =
    `${view.title} · frame ${view.root_frame} · ${drawn} entities, ${byChild.size} frames`;
  const gl = renderer.getContext();
  console.log(`${PREFIX} drew ${summary}; not drawn: ${[...skipped].join(", ") || "none"}; ` +
    `WebGL renderer ${gl.getParameter(gl.RENDERER)}`);
}

main().catch((err) => fail(String(err && err.stack ? err.stack : err)));
