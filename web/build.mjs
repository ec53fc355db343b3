// Copies the parts of three.js the viewer page uses from web/node_modules/ into
// emodiffusion/serve/static/vendor/three/, so the page loads nothing from outside localhost.
//
// It starts from the entry modules below and follows their relative imports, so whatever
// GLTFLoader and friends import in the pinned three version comes along. Bare `three`
// imports are resolved in the browser by the import map in static/index.html.
//
// Usage: (cd web && npm ci && node build.mjs)   or   make web

import fs from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const threeRoot = path.join(here, "node_modules", "three");
const vendorRoot = path.resolve(here, "..", "emodiffusion", "serve", "static", "vendor");
const outRoot = path.join(vendorRoot, "three");

const entries = [
  "build/three.module.js",
  "examples/jsm/loaders/GLTFLoader.js",
  "examples/jsm/controls/OrbitControls.js",
];

// Relative specifiers in static imports/exports ("from './x.js'", "import './x.js'") and in
// dynamic imports ("import('./x.js')").
const importPattern = /(?:\bfrom\s*|\bimport\s*\(?\s*)["'](\.{1,2}\/[^"']+)["']/g;

function fail(message) {
  console.error(`web/build.mjs: ${message}`);
  process.exit(1);
}

if (!fs.existsSync(path.join(threeRoot, "package.json"))) {
  fail(`${threeRoot} is missing: run 'npm ci' in web/ first`);
}
const version = JSON.parse(fs.readFileSync(path.join(threeRoot, "package.json"), "utf8")).version;

const seen = new Set();
const queue = [...entries];
while (queue.length > 0) {
  const relative = queue.shift();
  if (seen.has(relative)) continue;
  seen.add(relative);
  const source = path.join(threeRoot, relative);
  if (!fs.existsSync(source)) fail(`${source} (imported by the viewer's modules) does not exist`);
  const text = fs.readFileSync(source, "utf8");
  for (const match of text.matchAll(importPattern)) {
    const target = path.posix.normalize(path.posix.join(path.posix.dirname(relative), match[1]));
    if (target.startsWith("..")) fail(`${relative} imports ${match[1]}, outside the three package`);
    queue.push(target);
  }
}

// Build into a fresh folder beside the old one, then swap, so a failed build leaves the old copy.
const staging = path.join(vendorRoot, `.three-${process.pid}.tmp`);
fs.rmSync(staging, { recursive: true, force: true });
for (const relative of [...seen, "LICENSE"]) {
  const destination = path.join(staging, relative);
  fs.mkdirSync(path.dirname(destination), { recursive: true });
  fs.copyFileSync(path.join(threeRoot, relative), destination);
}
fs.writeFileSync(
  path.join(staging, "VERSION.json"),
  JSON.stringify({ package: "three", version, files: [...seen].sort() }, null, 2) + "\n",
);
fs.rmSync(outRoot, { recursive: true, force: true });
fs.renameSync(staging, outRoot);
console.log(`web/build.mjs: copied three ${version} (${seen.size} modules) to ${path.relative(process.cwd(), outRoot) || outRoot}`);
