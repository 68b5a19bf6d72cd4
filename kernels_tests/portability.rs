//! The binary works outside the checkout, and a run folder travels on its own:
//! configs and vehicles are compiled in, and a format-2 checkpoint carries its z_x rows
//! and text head.
use std::path::{Path, PathBuf};

/// No `env!("CARGO_MANIFEST_DIR")` in library or binary code (tests may use it).
#[test]
fn no_checkout_path_is_baked_into_the_binary() {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()) {
            if e.is_dir() {
                walk(&e, out);
            } else if e.extension().is_some_and(|x| x == "rs") {
                out.push(e);
            }
        }
    }
    let mut files = Vec::new();
    walk(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &mut files);
    assert!(files.len() > 50);
    let needle = ["CARGO_MANIFEST", "_DIR"].concat();
    for f in files.iter().filter(|f| !f.to_string_lossy().ends_with("_tests.rs")) {
        let text = std::fs::read_to_string(f).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap_or("");
        assert!(!code.contains(&needle), "{} uses {needle} at run time", f.display());
    }
}

fn zlik(bin: &Path, cwd: &Path, args: &[&str]) -> String {
    let out = std::process::Command::new(bin).current_dir(cwd).args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "zlik {}: {text}", args.join(" "));
    text
}

/// A copied binary, run from a folder outside the checkout: generate → sentence table
/// (imported vectors) → pretrain → embed-damage → train ZLIK, then predict from a copy
/// of the run folder with the dataset, the pre-training run and every table deleted.
#[test]
fn a_copied_binary_and_run_folder_predict_outside_the_checkout() {
    let root = std::env::temp_dir().join(format!("zlik-portable-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let work = root.join("work");
    std::fs::create_dir_all(&work).unwrap();
    let bin = root.join("zlik");
    std::fs::copy(env!("CARGO_BIN_EXE_zlik"), &bin).unwrap();
    let z = |args: &[&str]| zlik(&bin, &work, args);
    z(&["generate", "--preset", "tiny", "--out", "data"]);
    let sentences = zlik::text::dataset_descriptions(&[&work.join("data")]).unwrap();
    let damaged = zlik::text::dataset_descriptions(&[&work.join("data/train_4wd_damaged")]).unwrap();
    let mut r = zlik::rng::SplitMix64(3);
    let vectors: Vec<f32> = (0..sentences.len() * 384).map(|_| r.next_f32() - 0.5).collect();
    let header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 384), }}\n", sentences.len());
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend((header.len() as u16).to_le_bytes());
    npy.extend(header.as_bytes());
    npy.extend(vectors.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(work.join("v.npy"), npy).unwrap();
    std::fs::write(work.join("s.json"), serde_json::to_string(&sentences).unwrap()).unwrap();
    z(&["embed", "--import", "v.npy", "--import-sentences", "s.json", "--out", "sent.safetensors"]);
    let common =
        ["--config", "quick", "--data", "data", "--runs", "runs", "--max-steps", "3", "--device", "cpu"];
    z(&[&["pretrain", "--table", "sent.safetensors", "--name", "pre"][..], &common].concat());
    z(&["embed-damage", "--run", "runs/pre", "--table", "sent.safetensors", "--out", "z.safetensors"]);
    z(&[&["train", "--model", "zlik", "--damage", "z.safetensors", "--name", "z"][..], &common].concat());
    // The run travels; everything it was made from goes.
    std::fs::create_dir_all(root.join("elsewhere/z")).unwrap();
    for f in ["best.safetensors", "metrics.jsonl"] {
        std::fs::copy(work.join("runs/z").join(f), root.join("elsewhere/z").join(f)).unwrap();
    }
    for d in ["data", "runs"] {
        std::fs::remove_dir_all(work.join(d)).unwrap();
    }
    for f in ["sent.safetensors", "z.safetensors", "v.npy", "s.json"] {
        std::fs::remove_file(work.join(f)).unwrap();
    }
    let request = |text: &str| {
        serde_json::json!({"history": vec![vec![[0.1f32; 8]; 40]; 2], "future_cmds": vec![vec![[1.0f32, 0.0]; 10]; 2],
            "description": text})
        .to_string()
    };
    std::fs::write(work.join("req.json"), request(&damaged[0])).unwrap();
    let model = root.join("elsewhere/z").display().to_string();
    let out = z(&["predict", "--run", &model, "--input", "req.json", "--out", "out.json"]);
    assert!(out.contains("2 predictions of 10 steps"), "{out}");
    // A sentence it never saw: the embedded text head plus a sentence encoder.
    if let Some(minilm) = std::env::var_os("ZLIK_MINILM") {
        std::fs::write(work.join("new.json"), request("the left mirror is hanging off")).unwrap();
        let m = minilm.to_string_lossy().into_owned();
        z(&["predict", "--run", &model, "--input", "new.json", "--out", "new-out.json", "--encoder", &m]);
    }
    std::fs::remove_dir_all(&root).ok();
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().map(|e| e.unwrap().path()) {
        let dest = to.join(e.file_name().unwrap());
        if e.is_dir() {
            copy_tree(&e, &dest);
        } else {
            std::fs::copy(&e, &dest).unwrap();
        }
    }
}

/// A project folder (encoder, data, runs) moved as a whole: the run finds its encoder
/// through the path it recorded relative to itself, with no --encoder and no
/// $ZLIK_ENCODER; an encoder with other weights in that place is refused by name.
#[test]
fn a_moved_project_finds_its_encoder_and_another_encoder_is_refused() {
    let Some(minilm) = std::env::var_os("ZLIK_MINILM") else {
        eprintln!("ZLIK_MINILM unset: skipped (scripts/test.sh sets it)");
        return;
    };
    let root = std::env::temp_dir().join(format!("zlik-moved-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (before, after) = (root.join("project"), root.join("moved"));
    copy_tree(Path::new(&minilm), &before.join("encoders/minilm"));
    let bin = env!("CARGO_BIN_EXE_zlik");
    let z = |cwd: &Path, args: &[&str]| -> (bool, String) {
        let out = std::process::Command::new(bin)
            .current_dir(cwd)
            .args(args)
            .env_remove("ZLIK_MINILM")
            .env_remove("ZLIK_ENCODER")
            .output()
            .unwrap();
        let text =
            format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        (out.status.success(), text)
    };
    let ok = |cwd: &Path, args: &[&str]| {
        let (success, text) = z(cwd, args);
        assert!(success, "zlik {}: {text}", args.join(" "));
    };
    ok(&before, &["generate", "--preset", "tiny", "--out", "data"]);
    ok(&before, &["embed", "--encoder", "encoders/minilm", "--data", "data", "--out", "sent.safetensors"]);
    let common =
        ["--config", "tiny", "--data", "data", "--runs", "runs", "--max-steps", "3", "--device", "cpu"];
    ok(&before, &[&["pretrain", "--table", "sent.safetensors", "--name", "pre"][..], &common].concat());
    ok(
        &before,
        &["embed-damage", "--run", "runs/pre", "--table", "sent.safetensors", "--out", "z.safetensors"],
    );
    ok(
        &before,
        &[&["train", "--model", "zlik", "--damage", "z.safetensors", "--name", "z"][..], &common].concat(),
    );
    // BatchNorm counts travel as PyTorch stores them: 0-d int64, in the pre-training run
    // and in the text head the kinodynamics checkpoint carries.
    for (file, key) in [
        ("runs/pre/best.safetensors", "text_head.bn1.num_batches_tracked"),
        ("runs/pre/best.safetensors", "trajectory.proj_bn.num_batches_tracked"),
        ("runs/z/best.safetensors", "text_head.bn2.num_batches_tracked"),
    ] {
        let bytes = std::fs::read(before.join(file)).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let t = st.tensor(key).unwrap_or_else(|e| panic!("{file}: {key}: {e}"));
        assert_eq!((t.dtype(), t.shape()), (safetensors::Dtype::I64, &[][..]), "{file}: {key}");
        let n = i64::from_le_bytes(t.data().try_into().unwrap());
        assert!(n > 0, "{file}: {key} = {n}: pre-training ran training batches");
    }
    std::fs::rename(&before, &after).unwrap();
    let request = serde_json::json!({"history": vec![vec![[0.1f32; 8]; 40]; 1],
        "future_cmds": vec![vec![[1.0f32, 0.0]; 10]; 1], "description": "the left mirror is hanging off"});
    std::fs::write(after.join("req.json"), request.to_string()).unwrap();
    let predict =
        ["predict", "--run", "runs/z", "--input", "req.json", "--out", "out.json", "--device", "cpu"];
    ok(&after, &predict);
    // Other weights under the same folder name: refused, naming both encoders.
    let weights = after.join("encoders/minilm/model.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    bytes[600_000] ^= 0x40;
    std::fs::write(&weights, bytes).unwrap();
    let (success, text) = z(&after, &predict);
    assert!(!success && text.contains("embedded with") && text.contains("--encoder"), "{text}");
    std::fs::remove_dir_all(&root).ok();
}
