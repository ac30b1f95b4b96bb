// Validate a .glb with the Khronos glTF validator (npm: gltf-validator); prints its report
// as JSON. Usage: node scripts/validate_gltf.mjs FILE.glb  (install: make tools)
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, "..", ".tools", "package.json"));
const validator = require("gltf-validator");
const file = process.argv[2];
const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
  uri: path.basename(file), maxIssues: 200,
});
console.log(JSON.stringify(report));
