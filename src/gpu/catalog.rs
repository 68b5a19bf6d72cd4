//! Every WGSL module the backend builds, exactly as it is compiled, with the bind-group
//! layout of each entry point: what `zlik bench kernels --dump-wgsl` writes so that a
//! second WebGPU implementation (Dawn: `scripts/dawn_check.mjs`) and naga's other back
//! ends check the same code wgpu runs (docs/reliability.md, "GPU").
use super::{kernels, module_source, multi, Access, Compiler, Kernel};
use serde::Serialize;

/// Head dims the dump specialises attention at: the shipped configs' (VICReg 16, quick
/// 32, paper 64) and the ends of the supported range (1 and 128) plus an odd one.
pub const HEAD_DIMS: [usize; 6] = [1, 3, 16, 32, 64, 128];
/// Storage-buffer limits the optimizer kernels' group sizes are made for: WebGPU's
/// default (8), Dawn on lavapipe (16), wgpu on lavapipe (48) and past every cap.
pub const STORAGE_LIMITS: [u32; 4] = [8, 16, 48, 128];

#[derive(Serialize)]
pub struct Binding {
    pub binding: u32,
    /// `uniform`, `read-only-storage` or `storage` (WebGPU's buffer binding types).
    #[serde(rename = "type")]
    pub kind: &'static str,
}

#[derive(Serialize)]
pub struct Entry {
    pub entry: &'static str,
    pub bindings: Vec<Binding>,
}

#[derive(Serialize)]
pub struct Module {
    /// The backend's cache key of the module (a shader file, `+dh32` or `+…xG` when
    /// specialised or generated).
    pub key: &'static str,
    /// WebGPU features the module needs (`subgroups`).
    pub features: Vec<&'static str>,
    /// One of several group sizes of a many-tensor kernel (`multi.rs`): the backend
    /// uses the one that fits the device's storage-buffer limit, so a device runs only
    /// those whose bindings fit.
    pub sized_by_limit: bool,
    pub entries: Vec<Entry>,
    #[serde(skip)]
    pub source: String,
}

impl Module {
    /// The dump's file name: the key with `.wgsl` moved to the end.
    pub fn file_name(&self) -> String {
        format!("{}.wgsl", self.key.replacen(".wgsl", "", 1))
    }
}

fn entry(k: &Kernel) -> crate::error::Result<Entry> {
    let storage = k.bindings()?.into_iter().map(|(binding, a)| Binding {
        binding,
        kind: if a == Access::Read { "read-only-storage" } else { "storage" },
    });
    Ok(Entry {
        entry: k.entry,
        bindings: std::iter::once(Binding { binding: 0, kind: "uniform" }).chain(storage).collect(),
    })
}

/// Every module, in the WGSL the specification defines (`Compiler::Spec`); the
/// attention family only specialised (its `DH` is defined per head dim). Each entry
/// point with the bindings the backend's layout gives it.
pub fn modules() -> crate::error::Result<Vec<Module>> {
    let attention = |k: &Kernel| k.file == "attention.wgsl";
    let mut all: Vec<Kernel> = kernels::ALL.iter().filter(|k| !attention(k)).map(|k| **k).collect();
    for dh in HEAD_DIMS {
        all.extend(kernels::ALL.iter().filter(|k| attention(k)).map(|k| kernels::with_head_dim(k, dh)));
    }
    for limit in STORAGE_LIMITS {
        all.push(multi::sumsq_multi(multi::sumsq_group(limit)));
        all.push(multi::adamw_multi(multi::adamw_group(limit)));
    }
    let mut out: Vec<Module> = vec![];
    for k in &all {
        match out.iter_mut().find(|m| m.key == k.file) {
            Some(m) if m.entries.iter().any(|e| e.entry == k.entry) => {}
            Some(m) => m.entries.push(entry(k)?),
            None => {
                let source = module_source(k, Compiler::Spec);
                let features = if source.contains("enable subgroups;") { vec!["subgroups"] } else { vec![] };
                let sized_by_limit = k.file.starts_with("optim.wgsl+");
                out.push(Module { key: k.file, features, sized_by_limit, entries: vec![entry(k)?], source });
            }
        }
    }
    Ok(out)
}

/// Writes every module to `dir` (one `.wgsl` file each) and `manifest.json` (key, file,
/// features and entry points with their bindings).
pub fn dump(dir: &std::path::Path) -> crate::error::Result<Vec<Module>> {
    use crate::error::Error;
    std::fs::create_dir_all(dir).map_err(Error::io(dir, "cannot create the dump folder"))?;
    let modules = modules()?;
    let mut manifest = vec![];
    for m in &modules {
        let path = dir.join(m.file_name());
        crate::util::write_atomic(&path, m.source.as_bytes())?;
        let mut v = serde_json::to_value(m).map_err(|e| Error::Invalid(format!("manifest: {e}")))?;
        v["file"] = m.file_name().into();
        manifest.push(v);
    }
    let text = serde_json::to_string_pretty(&serde_json::json!({ "modules": manifest }))
        .map_err(|e| Error::Invalid(format!("manifest: {e}")))?;
    crate::util::write_atomic(&dir.join("manifest.json"), text.as_bytes())?;
    Ok(modules)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dump holds every kernel family, each entry once, attention only specialised,
    /// and the subgroup matmul with its directive first.
    #[test]
    fn the_dump_covers_every_kernel_once() {
        let ms = modules().unwrap();
        let entries: Vec<(&str, &str)> =
            ms.iter().flat_map(|m| m.entries.iter().map(move |e| (m.key, e.entry))).collect();
        let unique: std::collections::BTreeSet<_> = entries.iter().collect();
        assert_eq!(unique.len(), entries.len());
        for k in kernels::ALL.iter().filter(|k| k.file != "attention.wgsl") {
            assert!(entries.contains(&(k.file, k.entry)), "{} {}", k.file, k.entry);
        }
        assert!(!ms.iter().any(|m| m.key == "attention.wgsl"));
        assert_eq!(ms.iter().filter(|m| m.key.starts_with("attention.wgsl+dh")).count(), HEAD_DIMS.len());
        let sub = ms.iter().find(|m| m.key == "matmul_subgroup.wgsl").expect("the subgroup matmul");
        assert!(sub.source.starts_with("enable subgroups;") && sub.features == ["subgroups"]);
        assert!(ms.iter().filter(|m| m.key != sub.key).all(|m| !m.source.contains("enable ")));
    }

    /// naga, wgpu's WGSL front end, parses every module without the directive and (still)
    /// refuses `enable subgroups;`, so `Compiler::Naga` drops it. When naga accepts the
    /// directive this test fails: then give naga the specification's text.
    #[test]
    fn naga_parses_every_module_and_refuses_only_the_subgroups_directive() {
        use wgpu::naga::front::wgsl::parse_str;
        for m in modules().unwrap() {
            let naga: String =
                m.source.lines().filter(|l| !l.starts_with("enable ")).collect::<Vec<_>>().join("\n");
            if let Err(e) = parse_str(&naga) {
                panic!("{}: {}", m.key, e.emit_to_string(&naga));
            }
            assert_eq!(parse_str(&m.source).is_ok(), m.features.is_empty(), "{}", m.key);
        }
    }

    /// Each module declares exactly the bindings its entry points' layouts bind (each
    /// once, with the layout's access), all generated: the shader files declare none.
    #[test]
    fn every_module_declares_the_bindings_its_layouts_bind() {
        use wgpu::naga::{AddressSpace, StorageAccess};
        for k in kernels::ALL {
            assert!(k.src.matches("@binding").count() == 0, "{}: declares a binding by hand", k.file);
            assert!(
                k.inputs as usize <= k.reads.len() && k.outputs as usize <= k.writes.len(),
                "{}",
                k.entry
            );
        }
        for m in modules().unwrap() {
            let naga: String =
                m.source.lines().filter(|l| !l.starts_with("enable ")).collect::<Vec<_>>().join("\n");
            let module = wgpu::naga::front::wgsl::parse_str(&naga).expect("parses (the test above)");
            let mut declared = std::collections::BTreeMap::new();
            for (_, g) in module.global_variables.iter() {
                let Some(b) = &g.binding else { continue };
                let kind = match g.space {
                    AddressSpace::Uniform => "uniform",
                    AddressSpace::Storage { access } if access.contains(StorageAccess::STORE) => "storage",
                    AddressSpace::Storage { .. } => "read-only-storage",
                    _ => "other",
                };
                assert!(
                    declared.insert((b.group, b.binding), kind).is_none(),
                    "{}: binding {} twice",
                    m.key,
                    b.binding
                );
            }
            for e in &m.entries {
                for b in &e.bindings {
                    match declared.get(&(0, b.binding)) {
                        Some(kind) => {
                            assert_eq!(*kind, b.kind, "{} {}: binding {}", m.key, e.entry, b.binding)
                        }
                        None => {
                            panic!("{} {}: binding {} is bound but not declared", m.key, e.entry, b.binding)
                        }
                    }
                }
            }
        }
    }

    /// Layouts bind what the code uses: every matmul design within WebGPU's default of 8
    /// storage buffers, the attention backward without O; an entry point whose code
    /// reaches past its descriptor is refused by name.
    #[test]
    fn layouts_bind_what_the_code_uses() {
        for m in modules().unwrap() {
            for e in &m.entries {
                let storage = e.bindings.iter().filter(|b| b.kind != "uniform").count();
                if e.entry.starts_with("matmul") {
                    assert!(storage <= 8, "{} {}: {storage}", m.key, e.entry);
                }
                if e.entry == "attention_backward" {
                    assert!(!e.bindings.iter().any(|b| b.binding == 4), "{}: binds O", m.key);
                    assert!(!e.bindings.iter().any(|b| b.binding == 5), "{}: binds LSE", m.key);
                }
            }
        }
        let short = Kernel { inputs: 1, ..kernels::BINARY };
        let e = short.bindings().unwrap_err().to_string();
        assert!(e.contains("binary") && e.contains("uses binding 2"), "{e}");
    }
}
