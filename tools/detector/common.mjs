// Shared by reference.mjs and time_tfjs.mjs: flags, finding the TF.js
// packages outside the repository, and reading a graph model from disk.
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';

export function parseArgs(argv, flagNames) {
  const flags = new Set(flagNames);
  const out = {};
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (!a.startsWith('--')) throw new Error(`unexpected argument ${a}`);
    const key = a.slice(2);
    if (flags.has(key)) { out[key] = true; continue; }
    if (i + 1 >= argv.length) throw new Error(`--${key} needs a value`);
    out[key] = argv[++i];
  }
  return out;
}

export function makeLoader(tfjsDir) {
  const req = createRequire(import.meta.url);
  return (name) => {
    let resolved;
    try {
      if (tfjsDir) resolved = req.resolve(name, { paths: [path.resolve(tfjsDir)] });
      else resolved = req.resolve(name); // honours NODE_PATH
    } catch (e) {
      console.error(`cannot find ${name}: pass --tfjs DIR or set NODE_PATH to the node_modules holding it (see the header of this file)`);
      process.exit(3);
    }
    return { mod: req(resolved), file: resolved };
  };
}

export function pkgVersion(file, name) {
  // walk up from the resolved entry file to the package.json of `name`
  let dir = path.dirname(file);
  for (let i = 0; i < 8; i++) {
    const p = path.join(dir, 'package.json');
    if (fs.existsSync(p)) {
      const j = JSON.parse(fs.readFileSync(p, 'utf8'));
      if (j.name === name) return j.version;
    }
    dir = path.dirname(dir);
  }
  return 'unknown';
}

export function fileHandler(modelJsonPath) {
  return {
    load: async () => {
      const json = JSON.parse(fs.readFileSync(modelJsonPath, 'utf8'));
      const dir = path.dirname(modelJsonPath);
      const weightSpecs = [];
      const buffers = [];
      for (const group of json.weightsManifest) {
        for (const p of group.paths) buffers.push(fs.readFileSync(path.join(dir, p)));
        weightSpecs.push(...group.weights);
      }
      const all = Buffer.concat(buffers);
      const weightData = all.buffer.slice(all.byteOffset, all.byteOffset + all.byteLength);
      return {
        modelTopology: json.modelTopology,
        format: json.format,
        generatedBy: json.generatedBy,
        convertedBy: json.convertedBy,
        signature: json.signature,
        userDefinedMetadata: json.userDefinedMetadata,
        modelInitializer: json.modelInitializer,
        weightSpecs,
        weightData,
      };
    },
  };
}
