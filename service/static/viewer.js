// Three side-by-side 3D views (source pose, target at rest, result) with linked cameras.
// One WebGL canvas drawn in three scissored viewports with ONE camera and ONE OrbitControls: the cameras are
// linked by construction, and a single WebGL context is cheap (software rendering included).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { Rig, isSkeletal } from './rig.js';

const BASE = new THREE.Color('#c9c2b8');
const RED = new THREE.Color('#e02020');
const GREEN = new THREE.Color('#18a53a');
const AMBER = new THREE.Color('#f0a020');
const BLUE = new THREE.Color('#1f5fc4');
const UP = { x: [1, 0, 0], y: [0, 1, 0], z: [0, 0, 1], '-x': [-1, 0, 0], '-y': [0, -1, 0], '-z': [0, 0, -1] };
export const VIEWS = ['source_pose', 'target_rest', 'result'];
const ELEVATION = (8 * Math.PI) / 180;  // the camera's angle above the horizontal when it frames all

export class Viewer {
  static constructions = 0;  // viewers built on this page (one is right: the tests read it)

  constructor(canvas, { headers = {} } = {}) {
    Viewer.constructions += 1;
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.setScissorTest(true);
    this.camera = new THREE.PerspectiveCamera(30, 1, 0.01, 1000);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener('change', () => this.render());
    this.loader = new GLTFLoader();
    this.loader.setRequestHeader(headers);
    this.scenes = Object.fromEntries(VIEWS.map((name) => [name, makeScene()]));
    this.meshes = {};
    this.highlights = null;
    this.highlightOn = false;
    this.resultFlags = true;  // false while the result view shows an iteration (its highlights are the final's)
    this.group = null;  // {ids, centroid} of the contact group shown (hover in the contacts list)
    this.markers = {};
    this.shown = [...VIEWS];  // the views drawn, left to right (solo/hide)
    this.up = 'y';
    this.currentFrame = 0;  // of an animated (sequence) job: the frame its meshes show
    this.grids = {};
    this.wireframe = false;
    this.texture = true;  // draw a GLB's own material (its texture) where it has one (see setTexture)
    this.ghost = null;  // the source pose or the naive transfer drawn see-through in the result view (overlay)
    this.overlays = {};  // geometries that are no view's: {naive}
    canvas.addEventListener('dblclick', () => this.frame());
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  clear() {
    this.resultFlags = true;
    this.showGroup(null);
    this.setOverlay(null);
    for (const geometry of Object.values(this.overlays)) disposeGeometry(geometry);
    this.overlays = {};
    for (const name of VIEWS) this.setMesh(name, null);
    this.highlights = null;
    this.currentFrame = 0;
    this.setGround(null);
    this.render();
  }

  // Load GLB urls {source_pose, target_rest, result} (any subset) and frame them all. current(): whether the
  // caller still wants them once downloaded (another job opened meanwhile: they are dropped, nothing changes).
  async load(urls, up = 'y', current = () => true) {
    const entries = await Promise.all(Object.entries(urls).map(async ([name, url]) => [name,
                                                                                      await this.loadView(url)]));
    if (!current()) { for (const [, content] of entries) disposeContent(content); return false; }
    for (const [name, content] of entries) this.setMesh(name, content);
    if (this.frameCount()) this.showFrame(this.currentFrame);
    this.frame(up);
    return true;
  }

  // Frames of the animated meshes (a sequence job's source frames and result: the same count), 0 if none.
  frameCount() {
    return Math.max(0, ...Object.values(this.meshes).map((m) => m.userData.rig?.frames ??
                                                          (m.geometry.userData.frames?.deltas.length + 1 || 0)));
  }

  // Show frame k of every animated mesh, the source frames and the result in step. A skeletal result: its
  // mixer at the frame's key (the GPU skins it). Vertex animation: the positions base + delta k (k >= 1),
  // written on the CPU so that the dots, markers and bounds follow.
  showFrame(k) {
    this.currentFrame = k;
    for (const mesh of Object.values(this.meshes)) {
      mesh.userData.rig?.show(k);
      const frames = mesh.geometry?.userData.frames;
      if (!frames) continue;
      const position = mesh.geometry.attributes.position;
      const j = Math.max(0, Math.min(k, frames.deltas.length));
      if (j === 0) position.array.set(frames.base);
      else {
        const delta = frames.deltas[j - 1], out = position.array, base = frames.base;
        for (let i = 0; i < out.length; i++) out[i] = base[i] + delta[i];
      }
      position.needsUpdate = true;
      mesh.geometry.computeVertexNormals();
      mesh.geometry.computeBoundingSphere();
    }
    this.placeMarkers();
    this.render();
  }

  // What each view draws, for the tests: vertices of the mesh in its scene (0: none) and whether it is visible.
  summary() {
    return Object.fromEntries(VIEWS.map((name) => {
      const mesh = this.meshes[name], rig = mesh?.userData.rig;
      const drawn = !!mesh && this.scenes[name].children.includes(mesh) && mesh.visible;
      const count = drawn ? vertexCount(mesh) : 0;
      const centroid = drawn ? meanOf(mesh, Array.from({ length: count }, (_, i) => i)).toArray() : null;
      const map = drawn ? partsOf(mesh).find((m) => m.material.map?.image)?.material.map.image : null;
      return [name, { vertices: count, marker: !!this.markers[name]?.visible, group: this.group?.ids.length ?? 0,
                      shown: this.shown.includes(name),
                      frame: rig || mesh?.geometry.userData.frames ? this.currentFrame : null,
                      centroid, wireframe: !!mesh && partsOf(mesh).every((m) => m.material.wireframe),
                      grid: !!this.grids[name]?.visible, texture: map ? [map.width, map.height] : null,
                      ghost: name === 'result' ? this.ghost?.name ?? null : null,
                      // a skeletal result: its joints, its mixer's time (s) and the frame's key time
                      rig: rig ? { joints: rig.joints, time: rig.mixer.time, key: rig.times[rig.frame] } : null }];
    }));
  }

  // Show one contact group (GET /v1/jobs/{id}/contacts?vertices=true: vertex_ids, centroid on source_pose),
  // or none: a marker at its centroid on the source pose and at the same vertices' place in the result, and
  // its vertices in blue. A job listed before vertex_ids were kept: the group's size of contact vertices (the
  // highlights' kept and lost ones; every vertex before the job has finished) nearest the centroid.
  showGroup(group) {
    this.group = null;
    const source = this.meshes.source_pose;
    if (group?.vertex_ids && source) {
      const [cx, cy, cz] = group.centroid;
      this.group = { ids: group.vertex_ids, centroid: new THREE.Vector3(cx, cy, cz) };
    } else if (group && source) {
      const pos = source.geometry.attributes.position;
      const h = this.highlights;
      const candidates = h ? [...h.contacts_kept, ...h.contacts_lost] : Array.from({ length: pos.count }, (_, i) => i);
      const [cx, cy, cz] = group.centroid;
      const d = (i) => (pos.getX(i) - cx) ** 2 + (pos.getY(i) - cy) ** 2 + (pos.getZ(i) - cz) ** 2;
      const ids = candidates.filter((i) => i < pos.count).map((i) => [d(i), i]).sort((a, b) => a[0] - b[0])
        .slice(0, Math.max(1, group.vertices)).map(([, i]) => i);
      this.group = { ids, centroid: new THREE.Vector3(cx, cy, cz) };
    }
    for (const name of VIEWS) this.paint(name);
    this.placeMarkers();
    this.render();
  }

  placeMarkers() {
    for (const name of ['source_pose', 'result']) {
      let marker = this.markers[name];
      const mesh = this.meshes[name];
      if (!this.group || !mesh) { if (marker) marker.visible = false; continue; }
      if (!marker) {
        marker = new THREE.Mesh(new THREE.SphereGeometry(1, 16, 12),
                                new THREE.MeshBasicMaterial({ color: BLUE, depthTest: false, transparent: true,
                                                              opacity: 0.55 }));
        marker.renderOrder = 2;
        this.markers[name] = marker;
        this.scenes[name].add(marker);
      }
      const where = name === 'source_pose' ? this.group.centroid : meanOf(mesh, this.group.ids);
      marker.scale.setScalar(radiusOf(mesh) * 0.035);
      marker.position.copy(where);
      marker.visible = true;
    }
  }

  // What a view draws of a GLB: a skeletal animation (a skinned mesh and a clip: a sequence's result on the
  // target's own rig) as its own scene, a Rig; anything else as the geometry of its first mesh (loadGeometry).
  async loadView(url) {
    const gltf = await this.loader.loadAsync(url);
    return isSkeletal(gltf) ? new Rig(gltf) : geometryOf(gltf, url);
  }

  async loadGeometry(url) {
    return geometryOf(await this.loader.loadAsync(url), url);
  }

  // Draw ``content`` (a geometry, a Rig or null: nothing) in view ``name``, disposing what it drew before.
  // A geometry gets the page's plain material with vertex colours (paint); each mesh of a rig the plain colour
  // as well as its own material.
  setMesh(name, content) {
    const scene = this.scenes[name];
    const old = this.meshes[name];
    if (old) {
      scene.remove(old);
      if (old.userData.rig) old.userData.rig.dispose();
      else {
        old.userData.dots?.geometry.dispose();
        old.userData.plain.dispose();
        disposeGeometry(old.geometry);
      }
    }
    delete this.meshes[name];
    if (!content) return;
    if (content instanceof Rig) {
      for (const part of content.parts) {
        // the bind pose's normals, skinned on the GPU with the positions
        if (!part.geometry.attributes.normal) part.geometry.computeVertexNormals();
        // the file's own material (the target's colours, its texture if any), drawn while Texture is on;
        // GLTFLoader made it flat-shaded for a mesh that came without normals
        Object.assign(part.material, { side: THREE.DoubleSide, flatShading: false, needsUpdate: true });
        part.geometry.userData.material = part.material;
        part.userData.plain = new THREE.MeshStandardMaterial({ color: BASE, roughness: 0.8, metalness: 0.0,
                                                               side: THREE.DoubleSide });
      }
      content.root.userData.rig = content;
      this.meshes[name] = content.root;
      scene.add(content.root);
      this.useMaterial(name);
      return;
    }
    const n = content.attributes.position.count;
    content.setAttribute('color', new THREE.BufferAttribute(new Float32Array(n * 3), 3));
    const plain = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.8, metalness: 0.0,
                                                   side: THREE.DoubleSide });
    const mesh = new THREE.Mesh(content, plain);
    mesh.userData.plain = plain;
    this.meshes[name] = mesh;
    scene.add(mesh);
    this.useMaterial(name);
    this.paint(name);
  }

  // Whether any mesh shown has a texture of its own (the page's Texture toggle is offered then).
  hasTexture() {
    return Object.values(this.meshes).some((m) => partsOf(m).some((part) => part.geometry.userData.material));
  }

  // Texture on: the meshes with a texture draw it, and a rig's meshes their own materials; off, every mesh is
  // drawn in the page's colours. A view whose
  // highlights are shown (source pose, final result) draws the page's colours either way: the highlights are
  // the plain material's vertex colours (and a texture's own reds and greens would read as flags). The dots and
  // the group markers are drawn over either.
  setTexture(on) {
    this.texture = on;
    for (const name of VIEWS) this.useMaterial(name);
    this.render();
  }

  // Give the mesh of view ``name`` its textured or plain material, as setTexture says.
  useMaterial(name) {
    const mesh = this.meshes[name];
    if (!mesh) return;
    const flagged = this.highlightOn && (name === 'source_pose' || (name === 'result' && this.resultFlags));
    for (const part of partsOf(mesh)) {
      const textured = part.geometry.userData.material;
      part.material = textured && this.texture && !flagged ? textured : part.userData.plain;
      part.material.wireframe = this.wireframe;
    }
  }

  // Swap the result's vertex positions for those of a snapshot (same template: same count and order).
  async showResultPositions(url) {
    const mesh = this.meshes.result;
    if (!mesh) return;
    const geometry = await this.loadGeometry(url);
    mesh.geometry.attributes.position.array.set(geometry.attributes.position.array);
    mesh.geometry.attributes.position.needsUpdate = true;
    mesh.geometry.computeVertexNormals();
    mesh.geometry.computeBoundingSphere();
    disposeGeometry(geometry);
    this.placeMarkers();
    this.render();
  }

  setResultFlags(on) {
    this.resultFlags = on;
    this.useMaterial('result');
    this.paint('result');
    this.render();
  }

  // highlights: GET /v1/jobs/{id}/highlights (vertex index lists of the result)
  setHighlights(highlights) {
    this.highlights = highlights;
    for (const name of VIEWS) this.paint(name);
    this.render();
  }

  showHighlights(on) {
    this.highlightOn = on;
    for (const name of VIEWS) { this.useMaterial(name); this.paint(name); }
    this.render();
  }

  // Colour one mesh: base colour, then (toggle on) lost contacts amber, kept green, penetrations red last so
  // they win. On the source pose every contact vertex is green: those are the contacts to keep.
  // Penetrating vertices are inside another part and contact vertices face it (palms on hips, soles on the
  // ground), so the surface colour alone is mostly hidden: the flagged vertices are also drawn as dots on top.
  // A rig's meshes are drawn in the plain material's own colour: a skeletal result is a sequence job's, which
  // has no highlights or contact groups to paint.
  paint(name) {
    const mesh = this.meshes[name];
    if (!mesh || mesh.userData.rig) return;
    const colours = mesh.geometry.attributes.color;
    for (let i = 0; i < colours.count; i++) colours.setXYZ(i, BASE.r, BASE.g, BASE.b);
    const h = this.highlights;
    const flagged = [];
    const set = (ids, c) => {
      for (const i of ids) if (i < colours.count) { colours.setXYZ(i, c.r, c.g, c.b); flagged.push(i); }
    };

    if (this.highlightOn && h) {
      if (name === 'result' && this.resultFlags) {  // not on an iteration snapshot: these are the final's
        set(h.contacts_lost, AMBER);
        set(h.contacts_kept, GREEN);
        set(h.penetrating, RED);
        set(h.below_ground, RED);
      } else if (name === 'source_pose') {
        set(h.contacts_lost, GREEN);
        set(h.contacts_kept, GREEN);
      }
    }
    if (this.group && name !== 'target_rest') set(this.group.ids, BLUE);
    colours.needsUpdate = true;
    this.setDots(name, flagged);
  }

  // Dots at the flagged vertices, drawn over everything (depthTest off). They share the mesh's position and
  // colour attributes, so a snapshot's positions move them too.
  setDots(name, ids) {
    const mesh = this.meshes[name];
    if (mesh.userData.dots) { mesh.remove(mesh.userData.dots); mesh.userData.dots.geometry.dispose(); }
    mesh.userData.dots = null;
    if (!ids.length) return;
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', mesh.geometry.attributes.position);
    geometry.setAttribute('color', mesh.geometry.attributes.color);
    geometry.setIndex([...new Set(ids)]);
    const material = new THREE.PointsMaterial({ size: 4, sizeAttenuation: false, vertexColors: true,
                                                depthTest: false, transparent: true, opacity: 0.9 });
    mesh.userData.dots = new THREE.Points(geometry, material);
    mesh.userData.dots.renderOrder = 1;
    mesh.add(mesh.userData.dots);
  }

  // Frame all: look at the meshes from the character's front, a little from above (the ground grid reads as a
  // floor), far enough that their box (every frame of an animated one) fits both of the view's angles: a view is
  // a third of the canvas wide, and a wide result was cut off when only the vertical angle was used.
  frame(up = this.up) {
    this.up = up;
    const box = new THREE.Box3();
    for (const mesh of Object.values(this.meshes)) {
      if (mesh.userData.rig) { box.union(mesh.userData.rig.bounds); continue; }
      box.expandByObject(mesh);
      const frames = mesh.geometry.userData.frames;
      for (const delta of frames?.deltas ?? []) {
        const p = new THREE.Vector3();
        for (let i = 0; i < delta.length; i += 3 * 97) {  // a sample of each frame: enough for the bounds
          box.expandByPoint(p.set(frames.base[i] + delta[i], frames.base[i + 1] + delta[i + 1],
                                  frames.base[i + 2] + delta[i + 2]));
        }
      }
    }
    if (box.isEmpty()) return;
    const center = box.getCenter(new THREE.Vector3());
    const upVector = new THREE.Vector3(...(UP[up] || UP.y));
    this.camera.up.copy(upVector);
    // front: a horizontal axis orthogonal to up (+z for y-up characters, -y for z-up ones)
    const front = Math.abs(upVector.z) > 0.5 ? new THREE.Vector3(0, -1, 0) : new THREE.Vector3(0, 0, 1);
    const side = new THREE.Vector3().crossVectors(upVector, front);
    const direction = front.clone().multiplyScalar(Math.cos(ELEVATION)).addScaledVector(upVector, Math.sin(ELEVATION));
    // the box's corners seen from there: the distance at which each fits the two half-angles (with a margin)
    const tanV = Math.tan((this.camera.fov * Math.PI) / 360) * 0.92, tanH = tanV * this.camera.aspect;
    const viewUp = new THREE.Vector3().crossVectors(direction, side).normalize();
    let distance = 0;
    for (let k = 0; k < 8; k++) {
      const corner = new THREE.Vector3(k & 1 ? box.max.x : box.min.x, k & 2 ? box.max.y : box.min.y,
                                       k & 4 ? box.max.z : box.min.z).sub(center);
      const depth = corner.dot(direction);  // towards the camera
      distance = Math.max(distance, depth + Math.abs(corner.dot(side)) / tanH,
                          depth + Math.abs(corner.dot(viewUp)) / tanV);
    }
    this.camera.position.copy(center).addScaledVector(direction, distance);
    this.camera.near = distance / 100; this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(center);
    this.controls.update();
    this.render();
  }

  resize() {
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / Math.max(1, this.shown.length) / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  // Solo/hide: draw only the views ``names`` (in VIEWS order), each taking an equal share of the width.
  setShown(names) {
    this.shown = VIEWS.filter((v) => names.includes(v));
    this.resize();
    this.frame();
  }

  // A grid on the ground the solver used (height along the up axis, input units; null: none), in every view.
  setGround(height) {
    for (const name of VIEWS) {
      const grid = this.grids[name];
      if (grid) { this.scenes[name].remove(grid); grid.geometry.dispose(); grid.material.dispose(); }
      delete this.grids[name];
    }
    if (height == null) return;
    const up = new THREE.Vector3(...(UP[this.up] || UP.y));
    for (const name of VIEWS) {
      const grid = new THREE.GridHelper(4, 40, '#8d99a6', '#c3cbd3');  // 4 m, 10 cm squares
      grid.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), up);
      grid.position.copy(up).multiplyScalar(height);
      this.grids[name] = grid;
      this.scenes[name].add(grid);
    }
    this.render();
  }

  setWireframe(on) {
    this.wireframe = on;
    for (const name of VIEWS) this.useMaterial(name);
    this.render();
  }

  // Load a mesh that is no view's own, to lay over the result (the case's naive transfer).
  async loadOverlay(name, url) {
    if (this.overlays[name]) disposeGeometry(this.overlays[name]);
    this.overlays[name] = await this.loadGeometry(url);
  }

  // Overlay: the source pose (blue; sharing its geometry, so an animated source steps with the result) or the
  // naive transfer (orange) drawn see-through over the result; null: nothing.
  setOverlay(name) {
    if (this.ghost) { this.scenes.result.remove(this.ghost); this.ghost.material.dispose(); this.ghost = null; }
    const geometry = name === 'source_pose' ? this.meshes.source_pose?.geometry : this.overlays[name];
    if (geometry) {
      this.ghost = new THREE.Mesh(geometry, new THREE.MeshBasicMaterial({
        color: name === 'source_pose' ? BLUE : AMBER, transparent: true, opacity: 0.3, depthWrite: false,
        side: THREE.DoubleSide }));
      this.ghost.name = name;
      this.ghost.renderOrder = 1;
      this.scenes.result.add(this.ghost);
    }
    this.render();
  }

  render() {
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    const vw = Math.floor(w / Math.max(1, this.shown.length));
    this.renderer.setScissor(0, 0, w, h);
    this.renderer.setClearColor('#f4f6f8');
    this.renderer.clear();
    this.shown.forEach((name, k) => {
      this.renderer.setViewport(k * vw, 0, vw, h);
      this.renderer.setScissor(k * vw, 0, vw, h);
      this.renderer.render(this.scenes[name], this.camera);
    });
  }
}

// A geometry of loadGeometry's and the GLB material (and texture) it carries.
function disposeGeometry(geometry) {
  const material = geometry.userData.material;
  material?.map?.dispose();
  material?.dispose();
  geometry.dispose();
}

// A view's content as loadView gave it: a Rig or a geometry.
function disposeContent(content) {
  if (content instanceof Rig) content.dispose();
  else disposeGeometry(content);
}

// The first mesh of a GLB's geometry; its material, when it has a texture (keepTexture). A GLB whose mesh has
// morph targets is vertex animation: its frames as geometry.userData.frames.
function geometryOf(gltf, url) {
  let geometry = null, material = null;
  gltf.scene.traverse((o) => { if (!geometry && o.isMesh) ({ geometry, material } = o); });
  if (!geometry) throw new Error(`${url}: no mesh`);
  keepTexture(geometry, material);
  const targets = geometry.morphAttributes.position;
  if (targets?.length) {
    // an animated GLB (solver/io/sequences.py animated_glb): frame 0 the base, frame k morph target k-1, as
    // deltas. Kept as arrays and applied by showFrame instead of by the GPU.
    geometry.userData.frames = { base: geometry.attributes.position.array.slice(),
                                 deltas: targets.map((t) => t.array) };
    geometry.morphAttributes = {};
  }
  if (!geometry.attributes.normal) geometry.computeVertexNormals();
  return geometry;
}

// A GLB mesh's material, when it has a texture (a textured target's result keeps the target's UVs, material
// and texture), as geometry.userData.material (setMesh draws it; dispose with disposeGeometry); else disposed.
function keepTexture(geometry, material) {
  if (material?.map && geometry.attributes.uv) {
    material.side = THREE.DoubleSide;  // as the plain material: a view inside the body shows its back faces
    material.vertexColors = false;  // the colour attribute is the plain material's (paint)
    geometry.userData.material = material;
  } else material?.dispose();
}

// The meshes a view's object draws: the object itself, or a rig's meshes in its delivered vertex order.
function partsOf(mesh) {
  return mesh.userData.rig?.parts ?? [mesh];
}

function vertexCount(mesh) {
  return mesh.userData.rig?.vertexCount ?? mesh.geometry.attributes.position.count;
}

// The mean position of vertices ``ids`` of a view's object as it is shown now (a rig's skinned, in world space).
function meanOf(mesh, ids) {
  const rig = mesh.userData.rig, out = new THREE.Vector3(), v = new THREE.Vector3();
  const pos = mesh.geometry?.attributes.position;
  for (const i of ids) out.add(rig ? rig.vertexPosition(i, v) : v.fromBufferAttribute(pos, i));
  return out.divideScalar(Math.max(1, ids.length));
}

// The radius of a view's object: a rig's over all its frames, a geometry's as it is now.
function radiusOf(mesh) {
  if (mesh.userData.rig) return mesh.userData.rig.bounds.getBoundingSphere(new THREE.Sphere()).radius;
  mesh.geometry.computeBoundingSphere();
  return mesh.geometry.boundingSphere.radius;
}

function makeScene() {
  const scene = new THREE.Scene();
  scene.background = new THREE.Color('#f4f6f8');
  scene.add(new THREE.HemisphereLight('#ffffff', '#8a8070', 1.6));
  const key = new THREE.DirectionalLight('#ffffff', 1.8);
  key.position.set(1, 2, 3);
  scene.add(key);
  return scene;
}

// Whether this browser can give WebGL at all (else the page says so instead of throwing).
export function webglAvailable() {
  try {
    const c = document.createElement('canvas');
    return !!(c.getContext('webgl2') || c.getContext('webgl'));
  } catch { return false; }
}
