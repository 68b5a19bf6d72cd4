// A second WebGPU implementation checks our WGSL: Dawn (Chrome's, through the npm
// package `webgpu`, scripts/install_dawn.sh) compiles every module that
// `zlik bench kernels --dump-wgsl --out DIR` wrote, exactly as our backend builds it,
// and creates each entry point's compute pipeline with the bind-group layout our
// backend uses (DIR/manifest.json). Twice: on a device with the adapter's limits, and
// on one with WebGPU's default limits (8 storage buffers per stage, …), which is what a
// browser or a small GPU grants.
//
//   node scripts/dawn_check.mjs DIR
//
// Fails (exit 1) on any compile error or warning and on any pipeline that does not
// create. Then, on the default-limits device, it replays the kernel cases the dump wrote
// (DIR/cases.json, `src/gpu/cases.rs`: matmul in each design, fused attention forward
// and backward, LayerNorm and its residual form forward and backward, each dispatch as
// our backend recorded it) on the same inputs, and compares the outputs with the CPU
// backend's within atol + rtol·|ref|, printing the worst element.
// First it checks itself on shaders it must reject, so a pass means something.
import { readFileSync } from 'node:fs';
import { join, dirname } from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

const verbose = process.env.ZLIK_DAWN_VERBOSE === '1';
const say = (...a) => verbose && console.log(...a);
const root = join(dirname(fileURLToPath(import.meta.url)), '..');
const modulesDir = process.env.ZLIK_NODE_MODULES ?? join(root, '.ci-node', 'node_modules');

async function loadDawn() {
  try {
    return await import(pathToFileURL(join(modulesDir, 'webgpu', 'index.js')).href);
  } catch (e) {
    console.error(`dawn_check: no Dawn (npm webgpu) under ${modulesDir}: run scripts/install_dawn.sh (${e.message})`);
    process.exit(2);
  }
}

/// Compiles one module and creates its pipelines; returns the problems found.
async function check(device, code, entries, sizedByLimit = false) {
  const problems = [];
  device.pushErrorScope('validation');
  const module = device.createShaderModule({ code });
  say('  compiling');
  const info = await module.getCompilationInfo();
  say('  compiled');
  for (const m of info.messages) {
    if (m.type !== 'info') problems.push(`${m.type} at ${m.lineNum}:${m.linePos}: ${m.message}`);
  }
  const compiled = await device.popErrorScope();
  if (compiled) problems.push(`module: ${compiled.message}`);
  if (problems.length) return problems;
  for (const { entry, bindings } of entries) {
    const storage = bindings.filter((b) => b.type !== 'uniform').length;
    const allowed = device.limits.maxStorageBuffersPerShaderStage;
    if (storage > allowed) {
      if (!sizedByLimit) problems.push(`pipeline ${entry}: ${storage} storage buffers, the device allows ${allowed}`);
      continue;
    }
    device.pushErrorScope('validation');
    const layout = device.createBindGroupLayout({
      entries: bindings.map(({ binding, type }) => ({ binding, visibility: GPUShaderStage.COMPUTE, buffer: { type } })),
    });
    let failed = null;
    try {
      await device.createComputePipelineAsync({
        layout: device.createPipelineLayout({ bindGroupLayouts: [layout] }),
        compute: { module, entryPoint: entry },
      });
    } catch (e) {
      failed = e.message;
    }
    const err = await device.popErrorScope();
    const why = failed ?? err?.message;
    if (why) problems.push(`pipeline ${entry}: ${why.split('\n')[0]}`);
  }
  return problems;
}

/// Shaders Dawn must reject: a type error, a subgroup built-in without its directive,
/// and a binding the layout declares read-only that the shader writes.
async function selfTest(device) {
  const one = [{ entry: 'main', bindings: [{ binding: 0, type: 'read-only-storage' }] }];
  const bad = {
    'a type error': '@compute @workgroup_size(1) fn main() { let x: u32 = 1.5; }',
    'subgroups without `enable subgroups;`':
      '@group(0) @binding(0) var<storage, read> a: array<f32>;\n' +
      '@compute @workgroup_size(8) fn main(@builtin(subgroup_invocation_id) l: u32) { _ = subgroupBroadcast(a[l], 0u); }',
    'a written buffer bound read-only':
      '@group(0) @binding(0) var<storage, read_write> a: array<f32>;\n@compute @workgroup_size(1) fn main() { a[0] = 1.0; }',
  };
  for (const [what, code] of Object.entries(bad)) {
    say('self-test:', what);
    if ((await check(device, code, one)).length === 0) {
      console.error(`dawn_check: the check itself is broken: Dawn accepted ${what}`);
      process.exit(1);
    }
  }
}

/// Replays DIR/cases.json on `device`; returns the number of failures.
async function replay(device, manifest, features) {
  let cases;
  try {
    cases = JSON.parse(readFileSync(join(dir, 'cases.json'), 'utf8'));
  } catch (e) {
    console.log(`  ${process.env.CI === 'true' ? 'FAIL' : 'skipped'}: no kernel cases (${e.message})`);
    return process.env.CI === 'true' ? 1 : 0;
  }
  const byFile = new Map(manifest.modules.map((m) => [m.file, m]));
  const modules = new Map();
  const pipelines = new Map();
  const pipeline = (file, entry) => {
    const key = `${file} ${entry}`;
    if (!pipelines.has(key)) {
      if (!modules.has(file)) modules.set(file, device.createShaderModule({ code: readFileSync(join(dir, file), 'utf8') }));
      const { bindings } = byFile.get(file).entries.find((e) => e.entry === entry);
      const layout = device.createBindGroupLayout({
        entries: bindings.map(({ binding, type }) => ({ binding, visibility: GPUShaderStage.COMPUTE, buffer: { type } })),
      });
      const p = device.createComputePipeline({
        layout: device.createPipelineLayout({ bindGroupLayouts: [layout] }),
        compute: { module: modules.get(file), entryPoint: entry },
      });
      pipelines.set(key, { p, layout });
    }
    return pipelines.get(key);
  };
  let compared = 0;
  // One case's dispatches on fresh buffers; the number of outputs off the CPU's.
  const run = async (c, quiet) => {
    let failed = 0;
    const usage = GPUBufferUsage.STORAGE | GPUBufferUsage.COPY_SRC | GPUBufferUsage.COPY_DST;
    const bufs = c.buffers.map(({ len, init }) => {
      const b = device.createBuffer({ size: Math.max(4, 4 * len), usage });
      if (init) device.queue.writeBuffer(b, 0, new Float32Array(init));
      return b;
    });
    device.pushErrorScope('validation');
    const enc = device.createCommandEncoder();
    const pass = enc.beginComputePass();
    for (const d of c.dispatches) {
      const { p, layout } = pipeline(d.file, d.entry);
      const params = device.createBuffer({ size: 4 * d.params.length, usage: GPUBufferUsage.UNIFORM | GPUBufferUsage.COPY_DST });
      device.queue.writeBuffer(params, 0, new Uint32Array(d.params));
      const entries = [{ binding: 0, resource: { buffer: params } }].concat(
        d.bindings.map(([binding, i]) => ({ binding, resource: { buffer: bufs[i] } })),
      );
      pass.setPipeline(p);
      pass.setBindGroup(0, device.createBindGroup({ layout, entries }));
      pass.dispatchWorkgroups(...d.groups);
    }
    pass.end();
    const reads = c.outputs.map((o) => {
      const r = device.createBuffer({ size: bufs[o.buffer].size, usage: GPUBufferUsage.MAP_READ | GPUBufferUsage.COPY_DST });
      enc.copyBufferToBuffer(bufs[o.buffer], 0, r, 0, r.size);
      return r;
    });
    device.queue.submit([enc.finish()]);
    const err = await device.popErrorScope();
    if (err) {
      console.log(`  FAIL replay ${c.name}: ${err.message.split('\n')[0]}`);
      return 1;
    }
    for (const [k, o] of c.outputs.entries()) {
      await reads[k].mapAsync(GPUMapMode.READ);
      const got = new Float32Array(reads[k].getMappedRange().slice(0));
      let worst = { excess: -Infinity, i: 0 };
      for (let i = 0; i < o.expected.length; i++) {
        const want = o.expected[i];
        const excess = Math.abs(got[i] - want) - (c.atol + c.rtol * Math.abs(want));
        if (!(excess <= worst.excess)) worst = { excess: Number.isNaN(excess) ? Infinity : excess, i };
      }
      compared += quiet ? 0 : 1;
      const line = `${c.name} ${o.name}: worst element ${worst.i} Dawn ${got[worst.i]} CPU ${o.expected[worst.i]}`;
      if (worst.excess > 0) {
        if (!quiet) console.log(`  FAIL replay ${line} (beyond atol ${c.atol} + rtol ${c.rtol}·|ref|)`);
        failed++;
      } else {
        say(`  replay ${line}`);
      }
    }
    return failed;
  };
  // The comparison itself first: an expected value off by 1 must fail.
  const probe = structuredClone(cases[0]);
  probe.outputs[0].expected[0] += 1;
  if ((await run(probe, true)) !== 1) {
    console.error('dawn_check: the replay check is broken: a wrong expected value passed');
    return 1;
  }
  let failed = 0;
  for (const c of cases) {
    if (c.dispatches.some((d) => byFile.get(d.file)?.features.some((f) => !features.includes(f)))) {
      console.log(`  replay: skipped ${c.name} (the adapter lacks a feature)`);
      continue;
    }
    failed += await run(c, false);
  }
  console.log(`dawn_check, replay: ${cases.length} kernel cases, ${compared} outputs compared with the CPU backend, ${failed} failures`);
  return failed;
}

const dir = process.argv[2];
if (!dir) {
  console.error('usage: node scripts/dawn_check.mjs DIR   (DIR from `zlik bench kernels --dump-wgsl --out DIR`)');
  process.exit(2);
}
const manifest = JSON.parse(readFileSync(join(dir, 'manifest.json'), 'utf8'));
const { create, globals } = await loadDawn();
Object.assign(globalThis, globals);
// Held to the end: Dawn processes its events through the instance, and a collected
// instance leaves every pending promise (compilation info, pipelines) waiting forever.
const gpu = create([]);
const first = await gpu.requestAdapter();
if (!first) {
  console.error('dawn_check: Dawn found no WebGPU adapter (install a Vulkan driver: scripts/install_deps.sh)');
  process.exit(2);
}
const needs = new Set(manifest.modules.flatMap((m) => m.features));
const features = [...needs].filter((f) => first.features.has(f));
const limits = Object.fromEntries(
  Object.keys(Object.getPrototypeOf(first.limits)).map((k) => [k, first.limits[k]]).filter(([, v]) => typeof v === 'number'),
);
let failures = 0;
for (const [profile, requiredLimits] of [['adapter limits', limits], ['WebGPU default limits', {}]]) {
  // An adapter makes one device.
  const adapter = await gpu.requestAdapter();
  say(profile, 'device', JSON.stringify(requiredLimits));
  const device = await adapter.requestDevice({ requiredFeatures: features, requiredLimits });
  say(profile, 'device ready');
  if (profile === 'adapter limits') await selfTest(device);
  let pipelines = 0;
  for (const m of manifest.modules) {
    if (m.features.some((f) => !features.includes(f))) {
      console.log(`  ${profile}: skipped ${m.key} (the adapter lacks ${m.features.join(', ')})`);
      continue;
    }
    const code = readFileSync(join(dir, m.file), 'utf8');
    say(profile, m.key);
    for (const p of await check(device, code, m.entries, m.sized_by_limit)) {
      console.log(`  FAIL ${profile}: ${m.key}: ${p}`);
      failures++;
    }
    pipelines += m.entries.length;
  }
  console.log(`dawn_check, ${profile}: ${manifest.modules.length} modules, ${pipelines} pipelines`);
  if (profile !== 'adapter limits') failures += await replay(device, manifest, features);
  device.destroy();
}
const info = first.info ?? {};
console.log(`dawn_check: ${failures} failures (Dawn on ${info.description || info.vendor || 'an adapter'})`);
void gpu;
process.exit(failures ? 1 : 0);
