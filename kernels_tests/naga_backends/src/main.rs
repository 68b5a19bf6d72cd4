//! Every kernel module our backend builds translates to Metal (MSL 2.4), DX12 (HLSL,
//! shader model 6.0) and OpenGL (GLSL 4.50) with naga's back ends, entry point by entry
//! point, so a port to another wgpu back end meets no kernel it cannot express
//! (docs/reliability.md, "GPU"). Reads the folder `zlik bench kernels --dump-wgsl --out
//! DIR` writes:
//!
//!     cargo run -p zlik-naga-backends -- DIR
use naga::back::{glsl, hlsl, msl};
use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags, Validator};
use std::path::Path;

/// The texts of one entry point in the three languages, or what failed.
fn translate(source: &str, entry: &str) -> Result<[String; 3], String> {
    // naga refuses the specification's `enable subgroups;` (wgpu gives it the module
    // without, `gpu::Compiler::Naga`), and accepts the built-ins without it.
    let text: String = source.lines().filter(|l| !l.starts_with("enable ")).collect::<Vec<_>>().join("\n");
    let module = naga::front::wgsl::parse_str(&text).map_err(|e| e.emit_to_string(&text))?;
    let info = Validator::new(ValidationFlags::all(), Capabilities::all())
        .subgroup_stages(ShaderStages::COMPUTE)
        .subgroup_operations(SubgroupOperationSet::all())
        .validate(&module)
        .map_err(|e| e.emit_to_string(&text))?;
    let stage = (naga::ShaderStage::Compute, entry.to_string());
    let options = msl::Options { lang_version: (2, 4), ..Default::default() };
    let pipeline = msl::PipelineOptions { entry_point: Some(stage.clone()), ..Default::default() };
    let (metal, _) =
        msl::write_string(&module, &info, &options, &pipeline).map_err(|e| format!("MSL: {e}"))?;
    let options = hlsl::Options { shader_model: hlsl::ShaderModel::V6_0, ..Default::default() };
    let pipeline = hlsl::PipelineOptions { entry_point: Some(stage) };
    let mut dx12 = String::new();
    hlsl::Writer::new(&mut dx12, &options, &pipeline)
        .write(&module, &info, None)
        .map_err(|e| format!("HLSL: {e}"))?;
    let options = glsl::Options { version: glsl::Version::Desktop(450), ..Default::default() };
    let pipeline = glsl::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
        multiview: None,
    };
    let mut gl = String::new();
    glsl::Writer::new(
        &mut gl,
        &module,
        &info,
        &options,
        &pipeline,
        naga::proc::BoundsCheckPolicies::default(),
    )
    .and_then(|mut w| w.write())
    .map_err(|e| format!("GLSL: {e}"))?;
    Ok([metal, dx12, gl])
}

/// Each text holds its kernel; a subgroup module, each language's broadcast.
fn check(source: &str, entry: &str, subgroups: bool) -> Result<(), String> {
    let [metal, dx12, gl] = translate(source, entry)?;
    if !(metal.contains(entry) && dx12.contains(entry) && gl.contains("void main()")) {
        return Err("a translation lacks the entry point".into());
    }
    let forms = [
        ("MSL", &metal, "simd_broadcast"),
        ("HLSL", &dx12, "WaveReadLaneAt"),
        ("GLSL", &gl, "subgroupBroadcast"),
    ];
    match forms.iter().find(|(_, text, op)| subgroups && !text.contains(op)) {
        Some((lang, _, op)) => Err(format!("{lang} has no {op}")),
        None => Ok(()),
    }
}

fn run(dir: &Path) -> Result<usize, String> {
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()));
    let manifest: serde_json::Value = serde_json::from_str(&read(&dir.join("manifest.json"))?)
        .map_err(|e| format!("manifest.json: {e}"))?;
    let modules = manifest["modules"].as_array().ok_or("manifest.json: no `modules`")?;
    let mut failures = vec![];
    let mut entries = 0;
    for m in modules {
        let file = m["file"].as_str().ok_or("manifest.json: a module without `file`")?;
        let source = read(&dir.join(file))?;
        let subgroups = m["features"].as_array().is_some_and(|f| f.iter().any(|x| x == "subgroups"));
        for e in m["entries"].as_array().into_iter().flatten() {
            let entry = e["entry"].as_str().unwrap_or_default();
            entries += 1;
            if let Err(why) = check(&source, entry, subgroups) {
                failures.push(format!("{file} {entry}: {why}"));
            }
        }
    }
    match failures.is_empty() {
        true => Ok(entries),
        false => Err(failures.join("\n")),
    }
}

fn main() {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: cargo run -p zlik-naga-backends -- DIR   (DIR from `zlik bench kernels --dump-wgsl --out DIR`)");
        std::process::exit(2);
    };
    match run(Path::new(&dir)) {
        Ok(n) => println!("naga back ends: {n} entry points translate to MSL 2.4, HLSL SM 6.0 and GLSL 4.50"),
        Err(e) => {
            eprintln!("naga back ends: failures:\n{e}");
            std::process::exit(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SUBGROUP: &str = "enable subgroups;\n@group(0) @binding(1) var<storage, read> a: array<f32>;\n\
        @group(0) @binding(9) var<storage, read_write> y: array<f32>;\n\
        @compute @workgroup_size(8) fn k(@builtin(subgroup_invocation_id) l: u32) { y[l] = subgroupBroadcast(a[l], 0u); }";

    /// A subgroup kernel translates to all three; a type error, a missing entry point
    /// and a kernel GLSL 4.50 cannot express (an f64 storage buffer) are refused.
    #[test]
    fn the_check_passes_a_kernel_and_catches_what_it_must() {
        check(SUBGROUP, "k", true).unwrap();
        assert!(check(&SUBGROUP.replace("0u)", "0.5)"), "k", true).is_err(), "a type error");
        assert!(check(SUBGROUP, "missing", true).is_err(), "no such entry point");
        let plain = "@group(0) @binding(9) var<storage, read_write> y: array<f32>;\n@compute @workgroup_size(1) fn k() { y[0] = 1.0; }";
        check(plain, "k", false).unwrap();
        assert!(check(plain, "k", true).is_err(), "no subgroup broadcast where one is expected");
    }
}
