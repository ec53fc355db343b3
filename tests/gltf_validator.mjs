// Validate glTF / GLB files with the Khronos glTF-Validator (npm package "gltf-validator").
// Usage: GLTF_VALIDATOR_MODULE=/abs/path/node_modules/gltf-validator node tests/gltf_validator.mjs FILE...
// Prints one JSON line per file: {"file", "errors", "warnings", "issues": [{code, severity, message, pointer}]}.
import { createRequire } from "node:module";
import { readFileSync } from "node:fs";
import path from "node:path";

const require = createRequire(import.meta.url);
const validator = require(process.env.GLTF_VALIDATOR_MODULE || "gltf-validator");

let failed = false;
for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 200,
    externalResourceFunction: (uri) =>
      Promise.resolve(new Uint8Array(readFileSync(path.resolve(path.dirname(file), decodeURIComponent(uri))))),
  });
  const issues = (report.issues.messages || []).map((m) => ({
    code: m.code, severity: m.severity, message: m.message, pointer: m.pointer,
  }));
  console.log(JSON.stringify({
    file, errors: report.issues.numErrors, warnings: report.issues.numWarnings, issues,
  }));
  if (report.issues.numErrors > 0) failed = true;
}
process.exit(failed ? 1 : 0);
