// Validate one .glb/.gltf file with the Khronos glTF validator; prints its JSON report on stdout.
// Usage: node tests/js/gltf_validate.mjs FILE   (exit 0 whatever the result; the caller reads the report)
import { readFile } from 'node:fs/promises';
import validator from 'gltf-validator';

const path = process.argv[2];
const data = new Uint8Array(await readFile(path));
const report = await validator.validateBytes(data, { uri: path, format: path.endsWith('.glb') ? 'glb' : 'gltf' });
process.stdout.write(JSON.stringify(report));
