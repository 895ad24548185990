// A skeletal animation as its GLB delivers it (a sequence's result on the target's own rig,
// solver/rig/skeletal_glb.py): the file's own scene (skinned meshes on its joints, meshes parented to joints,
// corrective morph targets), its first clip played by a three.js AnimationMixer, one frame per key of the clip.
import * as THREE from 'three';

// Whether a loaded GLB is a skeletal animation: a skinned mesh and a clip to move its joints.
export function isSkeletal(gltf) {
  let skinned = false;
  gltf.scene.traverse((o) => { skinned ||= !!o.isSkinnedMesh; });
  return skinned && gltf.animations.length > 0;
}

export class Rig {
  constructor(gltf) {
    this.root = gltf.scene;
    this.clip = gltf.animations[0];
    this.times = keyTimes(this.clip);  // (F,) s: the time of frame k, the clip's k-th key
    this.mixer = new THREE.AnimationMixer(this.root);
    this.action = this.mixer.clipAction(this.clip);
    // the last key is the clip's end: held there, not wrapped round to the first
    this.action.setLoop(THREE.LoopOnce, 1);
    this.action.clampWhenFinished = true;
    this.action.play();
    this.parts = characterParts(gltf);
    this.offsets = [0];  // where each part's vertices start in the delivered order
    for (const mesh of this.parts) this.offsets.push(this.offsets.at(-1) + mesh.geometry.attributes.position.count);
    // three.js computes a skinned mesh's bounding sphere once, in whatever pose it is first drawn: with the
    // bones moving, culling by it could drop a mesh that is in view
    this.root.traverse((o) => { if (o.isMesh) o.frustumCulled = false; });
    this.frame = 0;
    this.bounds = this.boundsOverFrames();
  }

  get frames() { return this.times.length; }

  get vertexCount() { return this.offsets.at(-1); }

  get joints() { return this.parts.find((m) => m.isSkinnedMesh).skeleton.bones.length; }

  // Pose the scene at frame k (clamped to the clip): the mixer's time the frame's key time.
  show(k) {
    this.frame = Math.max(0, Math.min(k, this.frames - 1));
    // a LoopOnce action that reached the clip's end is paused there; reset() plays it from 0 again, and
    // setTime runs the mixer forward from 0 to the key, backwards as well as forwards
    this.action.reset();
    this.mixer.setTime(this.times[this.frame]);
    this.root.updateMatrixWorld(true);
    this.root.traverse((o) => { if (o.isSkinnedMesh) { o.boundingBox = null; o.boundingSphere = null; } });
  }

  // Vertex i of the delivered frames (the order solver/io/skinning.py reads the character in) as the scene
  // shows it now, in world space (the file's units under its nodes' transforms): the part's morph targets at
  // their keyed weights, then its skin (SkinnedMesh.getVertexPosition), then its node's world matrix.
  vertexPosition(i, target = new THREE.Vector3()) {
    let p = 0;
    while (i >= this.offsets[p + 1]) p++;
    const mesh = this.parts[p];
    return mesh.getVertexPosition(i - this.offsets[p], target).applyMatrix4(mesh.matrixWorld);
  }

  // The box holding every frame (a sample of each frame's vertices: enough for framing the camera).
  boundsOverFrames() {
    const box = new THREE.Box3(), v = new THREE.Vector3(), shown = this.frame;
    for (let k = 0; k < this.frames; k++) {
      this.show(k);
      for (let i = 0; i < this.vertexCount; i += 97) box.expandByPoint(this.vertexPosition(i, v));
    }
    this.show(shown);
    return box;
  }

  dispose() {
    this.mixer.stopAllAction();
    this.mixer.uncacheRoot(this.root);
    this.root.traverse((o) => {
      if (!o.isMesh) return;
      o.geometry.dispose();
      for (const material of new Set([o.material, o.userData.plain, o.geometry.userData.material].filter(Boolean))) {
        material.map?.dispose();
        material.dispose();
      }
    });
  }
}

// The clip's key times, every track's together, in order (s): the writer keys each frame once.
function keyTimes(clip) {
  const times = new Set();
  for (const track of clip.tracks) for (const t of track.times) times.add(t);
  return Float64Array.from([...times].sort((a, b) => a - b));
}

// The character's meshes, in the order its vertices are delivered (solver/io/gltf_scene.py characters): the
// skinned meshes by node, then the meshes parented to a joint by node, each mesh's primitives in order.
function characterParts(gltf) {
  const { associations } = gltf.parser;
  const node = (o) => {  // the glTF node of a mesh: its own, or its mesh group's for a primitive of several
    for (; o; o = o.parent) { const n = associations.get(o)?.nodes; if (n != null) return n; }
    return -1;
  };
  const underJoint = (o) => { for (o = o.parent; o; o = o.parent) if (o.isBone) return true; return false; };
  const parts = [];
  gltf.scene.traverse((o) => { if (o.isMesh && (o.isSkinnedMesh || underJoint(o))) parts.push(o); });
  const key = (o) => [o.isSkinnedMesh ? 0 : 1, node(o), associations.get(o)?.primitives ?? 0];
  return parts.sort((a, b) => {
    const ka = key(a), kb = key(b);
    return ka[0] - kb[0] || ka[1] - kb[1] || ka[2] - kb[2];
  });
}
