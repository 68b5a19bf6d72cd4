//! Kernel descriptors and the pipelines built from them: each module exactly as it is
//! compiled (parameter struct, storage bindings, `common.wgsl`, the family's file), and
//! one cached pipeline per entry point with the bind-group layout its bindings imply.
use super::params::Binding;
use super::{lock, GpuBackend};
use crate::error::{Error, Result};
use std::sync::{Arc, Mutex};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Access {
    Read,
    ReadWrite,
}

/// One WGSL entry point. Binding convention: 0 = parameter block, 1..=8 = read-only
/// inputs, 9..=12 = read-write outputs (updated in place or written).
#[derive(Clone, Copy)]
pub(crate) struct Kernel {
    pub file: &'static str,
    /// The family's code: no declarations of `P` or of storage buffers, which
    /// `module_source` generates from `params`, `reads` and `writes`.
    pub src: &'static str,
    /// The WGSL declaration of its family's parameter struct (`KernelParams::WGSL`).
    pub params: &'static str,
    /// Its family's storage bindings (`KernelParams::READS`, `WRITES`); empty for the
    /// generated many-tensor kernels, whose `src` declares its own (`multi.rs`).
    pub reads: &'static [Binding],
    pub writes: &'static [Binding],
    pub entry: &'static str,
    /// How many of `reads` and `writes` this entry point binds (a prefix of each).
    pub inputs: u32,
    pub outputs: u32,
    /// Binding of the first output: `FIRST_OUTPUT` for the kernels in `shaders/`,
    /// right after the inputs for generated many-tensor kernels (`multi.rs`).
    pub first_output: u32,
}

pub(crate) const FIRST_OUTPUT: u32 = 9;

/// The (file name, source) of a kernel whose WGSL is made at run time (specialised or
/// generated), made once per process and kept for it: pipelines and modules are cached
/// by file name, so each distinct source needs a name of its own that lives as long.
pub(crate) fn generated_source(file: String, make: impl FnOnce() -> String) -> (&'static str, &'static str) {
    type Sources = std::collections::HashMap<String, (&'static str, &'static str)>;
    static CACHE: Mutex<Option<Sources>> = Mutex::new(None);
    let mut cache = lock(&CACHE);
    let sources = cache.get_or_insert_with(Sources::new);
    if let Some(&entry) = sources.get(&file) {
        return entry;
    }
    let entry: (&'static str, &'static str) =
        (Box::leak(file.clone().into_boxed_str()), Box::leak(make().into_boxed_str()));
    sources.insert(file, entry);
    entry
}

/// Which WGSL front end a module is written for.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Compiler {
    /// The WGSL specification (Dawn, browsers): subgroup built-ins need `enable subgroups;`.
    Spec,
    /// naga, which wgpu uses: it still refuses that directive while it accepts the
    /// built-ins without it (https://github.com/gfx-rs/wgpu/issues/8202).
    Naga,
}

/// The WGSL declaration of storage buffer `name` at `binding`.
pub(crate) fn declare(binding: u32, name: &str, ty: &str, access: Access) -> String {
    let access = if access == Access::Read { "read" } else { "read_write" };
    format!("@group(0) @binding({binding}) var<storage, {access}> {name}: {ty};\n")
}

/// A kernel family's storage-buffer declarations: reads from binding 1, writes from the
/// kernel's first output binding.
fn storage_declarations(k: &Kernel) -> String {
    let reads = k.reads.iter().zip(1..).map(|(&(name, ty), b)| declare(b, name, ty, Access::Read));
    let writes =
        k.writes.iter().zip(k.first_output..).map(|(&(name, ty), b)| declare(b, name, ty, Access::ReadWrite));
    reads.chain(writes).collect()
}

/// A kernel's module exactly as it is compiled: its parameter struct and storage
/// bindings (generated), `common.wgsl`, then its file(s); enable directives first, as
/// WGSL requires.
pub(crate) fn module_source(k: &Kernel, compiler: Compiler) -> String {
    let body = format!(
        "{}{}\n{}\n{}",
        k.params,
        storage_declarations(k),
        include_str!("../../shaders/common.wgsl"),
        k.src
    );
    let (enables, rest): (Vec<&str>, Vec<&str>) =
        body.lines().partition(|l| l.trim_start().starts_with("enable "));
    match compiler {
        Compiler::Naga | Compiler::Spec if enables.is_empty() => body,
        Compiler::Naga => rest.join("\n"),
        Compiler::Spec => format!("{}\n{}", enables.join("\n"), rest.join("\n")),
    }
}

impl Kernel {
    /// Every storage binding the descriptor gives this entry point, in slot order.
    fn declared_bindings(&self) -> impl Iterator<Item = (u32, Access)> {
        let first_output = self.first_output;
        (1..=self.inputs)
            .map(|b| (b, Access::Read))
            .chain((0..self.outputs).map(move |o| (first_output + o, Access::ReadWrite)))
    }

    /// The storage bindings this entry point's layout binds: those of the descriptor the
    /// entry point's code reaches (naga's analysis of the module as compiled). A family
    /// declares every buffer any of its entries needs; binding only the used ones keeps
    /// e.g. the matmul designs within WebGPU's default of 8 storage buffers.
    pub(crate) fn bindings(&self) -> Result<Vec<(u32, Access)>> {
        use wgpu::naga::valid::{Capabilities, ValidationFlags, Validator};
        let fail = |problem: String| Error::Invalid(format!("{}::{}: {problem}", self.file, self.entry));
        let source = module_source(self, Compiler::Naga);
        let module =
            wgpu::naga::front::wgsl::parse_str(&source).map_err(|e| fail(e.emit_to_string(&source)))?;
        let info = Validator::new(ValidationFlags::all(), Capabilities::all())
            .validate(&module)
            .map_err(|e| fail(format!("{e:?}")))?;
        let index = module
            .entry_points
            .iter()
            .position(|e| e.name == self.entry)
            .ok_or_else(|| fail("no such entry point in the module".into()))?;
        let uses = info.get_entry_point(index);
        let used: Vec<u32> = module
            .global_variables
            .iter()
            .filter(|(h, _)| !uses[*h].is_empty())
            .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
            .filter(|&b| b != 0)
            .collect();
        let declared: Vec<(u32, Access)> = self.declared_bindings().collect();
        if let Some(b) = used.iter().find(|b| !declared.iter().any(|d| d.0 == **b)) {
            return Err(fail(format!(
                "its code uses binding {b}, which its descriptor ({} inputs, {} outputs) does not bind",
                self.inputs, self.outputs
            )));
        }
        Ok(declared.into_iter().filter(|d| used.contains(&d.0)).collect())
    }

    /// The tensor a launcher passes for binding `slot` (inputs from 1, outputs from
    /// `first_output`).
    pub(crate) fn operand<'a, T>(&self, slot: u32, inputs: &[&'a T], outputs: &[&'a T]) -> &'a T {
        if slot >= self.first_output {
            outputs[(slot - self.first_output) as usize]
        } else {
            inputs[slot as usize - 1]
        }
    }
}

pub(super) struct Pipe {
    pub(super) pipeline: wgpu::ComputePipeline,
    pub(super) layout: wgpu::BindGroupLayout,
    /// The storage bindings of `layout` (`Kernel::bindings`).
    pub(super) bindings: Vec<(u32, Access)>,
}

impl GpuBackend {
    pub(super) fn pipe(&self, k: &Kernel) -> Result<Arc<Pipe>> {
        if let Some(p) = lock(&self.pipes).get(&(k.file, k.entry)) {
            return Ok(p.clone());
        }
        let module = {
            let mut modules = lock(&self.modules);
            modules
                .entry(k.file)
                .or_insert_with(|| {
                    let src = module_source(k, Compiler::Naga);
                    self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some(k.file),
                        source: wgpu::ShaderSource::Wgsl(src.into()),
                    })
                })
                .clone()
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        let bindings = k.bindings()?;
        for &(binding, a) in &bindings {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: a == Access::Read },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(k.entry),
            entries: &entries,
        });
        let pl = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(k.entry),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(k.entry),
            layout: Some(&pl),
            module: &module,
            entry_point: Some(k.entry),
            compilation_options: Default::default(),
            cache: None,
        });
        self.check(&format!("compiling {}::{}", k.file, k.entry))?;
        let p = Arc::new(Pipe { pipeline, layout, bindings });
        lock(&self.pipes).insert((k.file, k.entry), p.clone());
        Ok(p)
    }
}
