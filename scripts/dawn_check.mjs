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
// Fails (exit 1) on any compile error or warning, and on any pipeline that does not
// create, except the kernels listed in OVER_DEFAULT_LIMITS under the default limits.
// First it checks itself on shaders it must reject, so a pass means something.
import { readFileSync } from 'node:fs';
import { join, dirname } from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

const verbose = process.env.ZLIK_DAWN_VERBOSE === '1';
const say = (...a) => verbose && console.log(...a);
const root = join(dirname(fileURLToPath(import.meta.url)), '..');
const modulesDir = process.env.ZLIK_NODE_MODULES ?? join(root, '.ci-node', 'node_modules');

// Entry points that need more than WebGPU's default of 8 storage buffers per stage (the
// buffers their code uses, as the manifest lists them): they run on adapters that grant
// more (every desktop driver and lavapipe grant 16 or more), not yet on a device with
// the default limits. An entry listed here that fits is a failure too (drop it).
// Empty since the LayerNorm statistics and the attention backward's (D, LSE) travel as
// pairs in one buffer (shaders/layernorm.wgsl, shaders/attention.wgsl).
const OVER_DEFAULT_LIMITS = new Map([]);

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
  const known = [];
  for (const m of manifest.modules) {
    if (m.features.some((f) => !features.includes(f))) {
      console.log(`  ${profile}: skipped ${m.key} (the adapter lacks ${m.features.join(', ')})`);
      continue;
    }
    const code = readFileSync(join(dir, m.file), 'utf8');
    say(profile, m.key);
    const failed = new Set();
    for (const p of await check(device, code, m.entries, m.sized_by_limit)) {
      const entry = p.match(/^pipeline (\w+):/)?.[1];
      failed.add(entry);
      if (profile !== 'adapter limits' && OVER_DEFAULT_LIMITS.has(entry)) {
        known.push(`${m.key} ${entry} (${OVER_DEFAULT_LIMITS.get(entry)})`);
      } else {
        console.log(`  FAIL ${profile}: ${m.key}: ${p}`);
        failures++;
      }
    }
    for (const e of m.entries) {
      if (profile !== 'adapter limits' && OVER_DEFAULT_LIMITS.has(e.entry) && !failed.has(e.entry)) {
        console.log(`  FAIL ${profile}: ${m.key} ${e.entry} fits the default limits now: drop it from OVER_DEFAULT_LIMITS`);
        failures++;
      }
    }
    pipelines += m.entries.length;
  }
  console.log(`dawn_check, ${profile}: ${manifest.modules.length} modules, ${pipelines} pipelines`);
  for (const k of known) console.log(`  known, over the default limits: ${k}`);
  device.destroy();
}
const info = first.info ?? {};
console.log(`dawn_check: ${failures} failures (Dawn on ${info.description || info.vendor || 'an adapter'})`);
void gpu;
process.exit(failures ? 1 : 0);
