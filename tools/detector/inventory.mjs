#!/usr/bin/env node
// Inventory of a TF.js graph model (model.json + .bin shards), as Markdown.
//
//   node tools/detector/inventory.mjs --model DIR/centernet.json [--shapes] [--tfjs DIR] [--nodes-only|--summary-only]
//
// Without --shapes it needs no packages (reads JSON + .bin, decodes float16/uint8/int32
// constants itself). With --shapes it also runs the graph once in TF.js (CPU backend)
// on an all-zero input to record every node's output shape; TF.js is then loaded as in
// reference.mjs (--tfjs DIR, else NODE_PATH).
// Used to generate the tables in tools/detector/centernet_ops.md and
// tools/detector/centernet_graph.md (see tools/detector/README.md).

import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';

const argv = process.argv.slice(2);
const args = {};
for (let i = 0; i < argv.length; i++) {
  const k = argv[i].replace(/^--/, '');
  if (['shapes', 'nodes-only', 'summary-only'].includes(k)) args[k] = true;
  else args[k] = argv[++i];
}
if (!args.model) { console.error('usage: inventory.mjs --model M.json [--shapes] [--tfjs DIR] [--nodes-only|--summary-only]'); process.exit(2); }

const json = JSON.parse(fs.readFileSync(args.model, 'utf8'));
const dir = path.dirname(args.model);
const nodes = json.modelTopology.node;

// ------------------------------------------------------------ weights
function halfToFloat(h) {
  const s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, m = h & 0x3ff;
  if (e === 0) return s * m * 2 ** -24;
  if (e === 31) return m ? NaN : s * Infinity;
  return s * (1 + m / 1024) * 2 ** (e - 15);
}
const specs = [];
const bufs = [];
for (const g of json.weightsManifest) { specs.push(...g.weights); for (const p of g.paths) bufs.push(fs.readFileSync(path.join(dir, p))); }
const bin = Buffer.concat(bufs);
const W = {};
let off = 0;
const sizeOf = (shape) => shape.reduce((a, b) => a * b, 1);
for (const s of specs) {
  const n = sizeOf(s.shape);
  const q = s.quantization;
  let vals = [];
  let bytes;
  if (q) {
    const bpv = q.dtype === 'uint8' ? 1 : 2;
    bytes = n * bpv;
    for (let i = 0; i < n; i++) {
      if (q.dtype === 'float16') vals.push(Math.fround(halfToFloat(bin.readUInt16LE(off + 2 * i))));
      else {
        const v = q.dtype === 'uint8' ? bin[off + i] : bin.readUInt16LE(off + 2 * i);
        vals.push(s.dtype === 'int32' ? Math.round(v * q.scale + q.min) : Math.fround(v * q.scale + q.min));
      }
    }
  } else {
    bytes = n * 4;
    for (let i = 0; i < n; i++) vals.push(s.dtype === 'int32' ? bin.readInt32LE(off + 4 * i) : s.dtype === 'bool' ? bin[off + i] : bin.readFloatLE(off + 4 * i));
    if (s.dtype === 'bool') bytes = n;
  }
  W[s.name] = { spec: s, offset: off, bytes, vals };
  off += bytes;
}
const consumed = off;

// ------------------------------------------------------------ attributes
const dec = (v) => {
  if ('s' in v) return Buffer.from(v.s, 'base64').toString('utf8');
  if ('list' in v) {
    const l = v.list;
    if (l.s) return l.s.map((x) => Buffer.from(x, 'base64').toString('utf8'));
    if (l.i) return l.i.map(Number);
    if (l.f) return l.f;
    if (l.type) return l.type;
    return [];
  }
  if ('i' in v) return Number(v.i);
  if ('f' in v) return v.f;
  if ('b' in v) return v.b;
  if ('type' in v) return v.type;
  if ('shape' in v) return v.shape.dim ? v.shape.dim.map((d) => Number(d.size)) : [];
  if ('tensor' in v) return `tensor(${v.tensor.dtype})`;
  return JSON.stringify(v);
};
const fmtShape = (s) => `[${s.join(',')}]`;
const fmtNum = (x) => (Number.isInteger(x) ? String(x) : String(Math.fround(x)));

function constDesc(name) {
  const w = W[name];
  if (!w) return null;
  const s = w.spec;
  if (w.vals.length <= 8) return `${fmtShape(s.shape)}${s.dtype === 'int32' ? 'i32' : 'f32'}=${w.vals.length === 1 && s.shape.length === 0 ? fmtNum(w.vals[0]) : '[' + w.vals.map(fmtNum).join(',') + ']'}`;
  return `${fmtShape(s.shape)}${s.dtype === 'int32' ? 'i32' : 'f32'}`;
}

// ------------------------------------------------------------ shapes (optional)
let shapes = {};
if (args.shapes) {
  const req = createRequire(import.meta.url);
  const resolve = (n) => (args.tfjs ? req.resolve(n, { paths: [path.resolve(args.tfjs)] }) : req.resolve(n));
  const tf = req(resolve('@tensorflow/tfjs'));
  await tf.setBackend('cpu');
  const handler = { load: async () => ({ modelTopology: json.modelTopology, format: json.format, signature: json.signature, weightSpecs: specs, weightData: bin.buffer.slice(bin.byteOffset, bin.byteOffset + bin.byteLength) }) };
  const model = await tf.loadGraphModel(handler);
  const ph = nodes.find((n) => n.op === 'Placeholder');
  const inShape = dec(ph.attr.shape);
  const names = [];
  for (const n of nodes) {
    if (n.op === 'Const' || n.op === 'Placeholder') continue;
    names.push(n.name);
    if (['TopKV2', 'SplitV', 'Split', 'Unpack'].includes(n.op)) {
      const k = n.op === 'TopKV2' ? 2 : dec(n.attr.num_split || n.attr.num || { i: '2' });
      for (let j = 1; j < k; j++) names.push(`${n.name}:${j}`);
    }
  }
  const x = tf.zeros(inShape);
  const outs = model.execute({ [ph.name]: x }, names);
  names.forEach((nm, i) => { shapes[nm] = `${fmtShape(outs[i].shape)}${outs[i].dtype === 'float32' ? '' : ' ' + outs[i].dtype}`; });
  tf.dispose(outs);
}

// ------------------------------------------------------------ summary
const out = [];
const p = (s = '') => out.push(s);
if (!args['nodes-only']) {
  const counts = {};
  for (const n of nodes) counts[n.op] = (counts[n.op] || 0) + 1;
  p(`Model: \`${path.basename(args.model)}\` format=${json.format} generatedBy=${json.generatedBy} convertedBy=${json.convertedBy}`);
  p(`Nodes: ${nodes.length}; distinct ops: ${Object.keys(counts).length}`);
  p();
  p('| op | count |');
  p('| --- | ---: |');
  for (const [op, c] of Object.entries(counts).sort((a, b) => b[1] - a[1] || a[0].localeCompare(b[0]))) p(`| ${op} | ${c} |`);
  p();
  p('Attributes per op (decoded; value: number of nodes):');
  p();
  const agg = {};
  for (const n of nodes) {
    for (const [k, v] of Object.entries(n.attr || {})) {
      const key = JSON.stringify(dec(v));
      ((agg[n.op] ||= {})[k] ||= {})[key] = (agg[n.op][k][key] || 0) + 1;
    }
  }
  p('| op | attribute | values |');
  p('| --- | --- | --- |');
  for (const op of Object.keys(agg).sort()) {
    for (const k of Object.keys(agg[op]).sort()) {
      const vals = Object.entries(agg[op][k]).sort((a, b) => b[1] - a[1]);
      const txt = vals.length > 6 ? `${vals.length} distinct` : vals.map(([v, c]) => `\`${v}\`: ${c}`).join(', ');
      p(`| ${op} | ${k} | ${txt} |`);
    }
  }
  p();
  p('Signature:');
  p();
  for (const [kind, m] of Object.entries(json.signature || {})) {
    for (const [k, v] of Object.entries(m)) p(`- ${kind.slice(0, -1)} \`${k}\` (node \`${v.name}\`): ${v.dtype} ${fmtShape(v.tensorShape.dim.map((d) => Number(d.size)))}`);
  }
  p();
  p('Weights manifest:');
  p();
  json.weightsManifest.forEach((g, gi) => {
    p(`- group ${gi}: paths ${JSON.stringify(g.paths)}, ${g.weights.length} entries`);
  });
  const byKind = {};
  let elems = 0, floatElems = 0;
  for (const s of specs) {
    const k = `${s.dtype}${s.quantization ? ' quantized as ' + s.quantization.dtype : ' (plain)'}`;
    const n = sizeOf(s.shape);
    byKind[k] ||= { entries: 0, elements: 0, bytes: 0 };
    byKind[k].entries++; byKind[k].elements += n; byKind[k].bytes += W[s.name].bytes;
    elems += n; if (s.dtype === 'float32') floatElems += n;
  }
  p();
  p('| dtype / storage | entries | elements | bytes |');
  p('| --- | ---: | ---: | ---: |');
  for (const [k, v] of Object.entries(byKind)) p(`| ${k} | ${v.entries} | ${v.elements} | ${v.bytes} |`);
  p();
  p(`Total elements ${elems} (float ${floatElems}); bytes consumed ${consumed} of ${bin.length} in the shard(s).`);
  const uq = specs.filter((s) => s.quantization && s.quantization.dtype !== 'float16');
  if (uq.length) {
    p();
    p('Affine-quantised entries (uint8/uint16: value = q*scale + min):');
    for (const s of uq) p(`- \`${s.name}\` ${fmtShape(s.shape)} ${s.quantization.dtype} scale=${s.quantization.scale} min=${s.quantization.min}`);
  }
  p();
}

if (!args['summary-only']) {
  if (args['nodes-only']) {
    p(`# ${path.basename(args.model)}: every non-Const node, in file order`);
    p();
    p(`Generated by \`node tools/detector/inventory.mjs --model ${path.basename(args.model)} --nodes-only${args.shapes ? ' --shapes' : ''}\` (see tools/detector/README.md); do not edit by hand.`);
    p('Inputs that are constants show `[shape]dtype` and, for at most 8 elements, their decoded values (float16 already widened).');
    p('Attributes that are always the same (T, data_format=NHWC, dilations=1, use_cudnn_on_gpu, explicit_paddings=[], num_args=1, epsilon=0, index dtypes) are left out; see centernet_ops.md.');
    p(args.shapes ? 'Output shapes were recorded by running TF.js 4.22 (CPU backend) on a zero input; dtype is float32 unless stated.' : '');
    p();
  }
  p('| # | op | node | inputs | attrs | output |');
  p('| ---: | --- | --- | --- | --- | --- |');
  const skip = new Set(['T', 'use_cudnn_on_gpu', 'explicit_paddings', 'num_args', 'data_format', 'dilations', '_grappler_ArithmeticOptimizer_MinimizeBroadcasts', 'epsilon', 'Tidx', 'Tshape', 'Index', 'Tdim', 'Tperm', 'Tpaddings', 'Tlen', 'Taxis', 'Tindices', 'Tparams', 'Truncate', 'incompatible_shape_error', 'validate_indices']);
  let idx = 0;
  for (const n of nodes) {
    if (n.op === 'Const') continue;
    const ins = (n.input || []).map((i) => { const c = constDesc(i); return c ? `const \`${i}\` ${c}` : `\`${i}\``; }).join('<br>');
    const at = Object.entries(n.attr || {}).filter(([k]) => !skip.has(k)).map(([k, v]) => `${k}=${JSON.stringify(dec(v))}`).join(' ');
    const sh = [shapes[n.name], shapes[`${n.name}:1`] ? `:1 ${shapes[`${n.name}:1`]}` : null].filter(Boolean).join('<br>');
    p(`| ${idx++} | ${n.op} | \`${n.name}\` | ${ins} | ${at} | ${sh} |`);
  }
}
process.stdout.write(out.join('\n') + '\n');
