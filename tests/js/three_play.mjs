// Load an animated .glb with three.js's GLTFLoader and play its first clip with an AnimationMixer;
// prints the clip and the morph target influences at the given times (seconds) as JSON.
// Usage: node tests/js/three_play.mjs FILE T1 T2 ...
import { readFile } from 'node:fs/promises';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const data = await readFile(process.argv[2]);
const times = process.argv.slice(3).map(Number);
const buf = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
new GLTFLoader().parse(buf, '', (gltf) => {
  const mesh = gltf.scene.getObjectByProperty('type', 'Mesh');
  const clip = gltf.animations[0];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  mixer.clipAction(clip).play();
  const influences = times.map((t) => { mixer.setTime(t); return Array.from(mesh.morphTargetInfluences); });
  process.stdout.write(JSON.stringify({ duration: clip.duration, vertices: mesh.geometry.attributes.position.count,
    morphAttributes: Object.keys(mesh.geometry.morphAttributes), influences }));
}, (e) => { console.error(e); process.exit(1); });
