//! PyTorch weights in: a `state_dict` saved with `safetensors.torch.save_file` loaded into
//! a model by name (`zlik import-torch`), strictly — every tensor present, same shapes,
//! nothing left over — like `load_state_dict(strict=True)`.
use super::checkpoint::Checkpoint;
use super::fit::BEST;
use crate::error::{Error, Result};
use crate::nn::Module;
use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;
use std::path::Path;

pub type StateDict = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// Every f32 tensor of a safetensors file, and BatchNorm's `num_batches_tracked` (int64)
/// as its value; any other dtype is an error naming the tensor.
pub fn read_state_dict(path: &Path) -> Result<StateDict> {
    let bytes = crate::util::read_file(path, "state dict", "save one with safetensors.torch.save_file")?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::Invalid(format!("{}: not a safetensors file ({e})", path.display())))?;
    let mut out = StateDict::new();
    for (name, t) in st.tensors() {
        match t.dtype() {
            Dtype::F32 => {
                let v =
                    t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
                out.insert(name, (t.shape().to_vec(), v));
            }
            // Decoded at any shape: `assign_checked` refuses a counter that is not 0-d or
            // not a count, by name.
            Dtype::I64 if name.ends_with("num_batches_tracked") => {
                let v = t
                    .data()
                    .chunks_exact(8)
                    .map(|b| i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f32)
                    .collect();
                out.insert(name, (t.shape().to_vec(), v));
            }
            d => {
                return Err(Error::Invalid(format!(
                    "{}: tensor `{name}` is {d:?}; save the weights as float32 (model.float())",
                    path.display()
                )))
            }
        }
    }
    Ok(out)
}

/// Copy `sd` into `m`; keys may carry a `model.` prefix (a zlik checkpoint) or not.
pub fn assign(m: &dyn Module, sd: &StateDict, path: &Path) -> Result<()> {
    let strip = |k: &str| k.strip_prefix("model.").unwrap_or(k).to_string();
    let sd: BTreeMap<String, &(Vec<usize>, Vec<f32>)> = sd.iter().map(|(k, v)| (strip(k), v)).collect();
    let named = m.named_tensors();
    for (name, t, role) in &named {
        if *role == crate::nn::Role::Counter && !sd.contains_key(name) {
            continue; // a count, not a weight: a state dict without it still loads
        }
        let why = "from the state dict";
        super::checkpoint::assign_checked((name, *role), sd.get(name).copied(), t, why, path)?;
    }
    if let Some(extra) = sd.keys().find(|k| !named.iter().any(|(n, _, _)| n == *k)) {
        return Err(Error::Invalid(format!(
            "{}: unexpected tensor `{extra}` (a model of another kind or config?)",
            path.display()
        )));
    }
    Ok(())
}

/// A new run folder `out` whose model weights come from `state`, everything else
/// (config, normaliser, window, z_x rows, text head) from the run `from`.
pub fn import(state: &Path, from: &Path, out: &Path) -> Result<()> {
    let base = super::run::model_file(from);
    crate::util::refuse_overwriting(
        &[("--out", out), ("--out", &out.join(BEST))],
        &[("STATE", state), ("--run", from), ("--run checkpoint", &base)],
    )?;
    let mut c = Checkpoint::load(&base)?;
    let l = super::run::model_from(&c, &base, &crate::device::Device::cpu())?;
    assign(&l.model, &read_state_dict(state)?, state)?;
    c.put_named(&crate::nn::named_under(&[("model", &l.model)]))?;
    c.meta.insert("imported_from".into(), crate::util::absolute(state));
    crate::util::ensure_writable_dir(out)?;
    c.save(&out.join(BEST))
}
