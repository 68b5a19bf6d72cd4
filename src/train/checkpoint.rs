//! Checkpoints (SPEC §4): `safetensors` holding named f32 tensors, with string metadata
//! beside them (config, normalisation statistics, text-encoder identity, trainer state),
//! written atomically so a killed run leaves the previous checkpoint intact.
use crate::autograd::Tensor;
use crate::error::{Error, Result};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

pub struct Checkpoint {
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    pub meta: BTreeMap<String, String>,
}

impl Checkpoint {
    pub fn new() -> Self {
        Self { tensors: BTreeMap::new(), meta: BTreeMap::new() }
    }

    /// Add `prefix.0`, `prefix.1`, … in order (a model's `params()` order is fixed by
    /// its config, and shapes are checked on load).
    pub fn put_all(&mut self, prefix: &str, ts: &[Tensor]) -> Result<()> {
        for (i, t) in ts.iter().enumerate() {
            self.tensors.insert(format!("{prefix}.{i}"), (t.shape().to_vec(), t.to_vec()?));
        }
        Ok(())
    }

    /// Overwrite `ts` in place from `prefix.i`; names and shapes must match exactly.
    pub fn take_all(&self, prefix: &str, ts: &[Tensor], path: &Path) -> Result<()> {
        let count =
            self.tensors.keys().filter(|k| k.rsplit_once('.').is_some_and(|(p, _)| p == prefix)).count();
        if count != ts.len() {
            return Err(Error::Invalid(format!(
                "{}: `{prefix}` holds {count} tensors, the model built from the stored config has {}; \
                 the checkpoint belongs to another model or config",
                path.display(),
                ts.len()
            )));
        }
        self.take_from(prefix, 0, ts, path)
    }

    /// Overwrite `ts` from `prefix.offset`, `prefix.offset+1`, … (one part of a model).
    pub fn take_from(&self, prefix: &str, offset: usize, ts: &[Tensor], path: &Path) -> Result<()> {
        let count =
            self.tensors.keys().filter(|k| k.rsplit_once('.').is_some_and(|(p, _)| p == prefix)).count();
        if count < offset + ts.len() {
            return Err(Error::Invalid(format!(
                "{}: `{prefix}` holds {count} tensors, the model built from the stored config has {}; \
                 the checkpoint belongs to another model or config",
                path.display(),
                ts.len()
            )));
        }
        for (i, t) in ts.iter().enumerate() {
            let name = format!("{prefix}.{}", offset + i);
            let Some((shape, v)) = self.tensors.get(&name) else {
                return Err(Error::Invalid(format!(
                    "{}: tensor `{name}` is missing (the file's `{prefix}.*` names have gaps); the checkpoint is corrupt",
                    path.display()
                )));
            };
            if shape != t.shape() {
                return Err(Error::Invalid(format!(
                    "{}: tensor `{name}` has shape {shape:?}, the model expects {:?}",
                    path.display(),
                    t.shape()
                )));
            }
            t.assign(v)?;
        }
        Ok(())
    }

    pub fn meta(&self, key: &str, path: &Path) -> Result<&str> {
        self.meta.get(key).map(String::as_str).ok_or_else(|| {
            Error::Invalid(format!("{}: metadata `{key}` is missing; not a zlik checkpoint?", path.display()))
        })
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let views = self
            .tensors
            .iter()
            .map(|(k, (shape, v))| {
                TensorView::new(Dtype::F32, shape.clone(), bytemuck::cast_slice(v))
                    .map(|t| (k.clone(), t))
                    .map_err(|e| Error::Invalid(format!("{}: tensor {k}: {e}", path.display())))
            })
            .collect::<Result<Vec<_>>>()?;
        let meta: HashMap<String, String> = self.meta.clone().into_iter().collect();
        let bytes = safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Invalid(format!("{}: cannot serialise: {e}", path.display())))?;
        crate::util::write_atomic(path, &bytes)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::util::read_file(path, "checkpoint", "train one with `zlik train`")?;
        Self::from_bytes(path, &bytes)
    }

    /// [`Checkpoint::load`] on bytes in memory; `path` only names them in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let corrupt = |e: safetensors::SafeTensorError| {
            Error::Invalid(format!("{}: corrupt or truncated checkpoint ({e})", path.display()))
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(corrupt)?;
        let st = SafeTensors::deserialize(bytes).map_err(corrupt)?;
        let mut tensors = BTreeMap::new();
        for (name, t) in st.tensors() {
            if t.dtype() != Dtype::F32 {
                return Err(Error::Invalid(format!(
                    "{}: tensor {name} is {:?}, not f32",
                    path.display(),
                    t.dtype()
                )));
            }
            let v: Vec<f32> =
                t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::Invalid(format!(
                    "{}: tensor {name} holds a non-finite value at {i}; the run diverged before this save",
                    path.display()
                )));
            }
            tensors.insert(name, (t.shape().to_vec(), v));
        }
        let meta = header.metadata().clone().unwrap_or_default().into_iter().collect();
        Ok(Self { tensors, meta })
    }
}

impl Default for Checkpoint {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_in_tensor_names_are_an_error_not_a_panic() {
        // Found by the fuzzer: as many `param.*` tensors as the model has, but not 0..n.
        let dev = crate::device::Device::cpu();
        let ts = [
            Tensor::from_vec(vec![1.0], &[1], &dev).unwrap(),
            Tensor::from_vec(vec![2.0], &[1], &dev).unwrap(),
        ];
        let mut c = Checkpoint::new();
        c.tensors.insert("param.0".into(), (vec![1], vec![3.0]));
        c.tensors.insert("param.7".into(), (vec![1], vec![4.0]));
        let e = c.take_all("param", &ts, Path::new("x.safetensors")).unwrap_err().to_string();
        assert!(e.contains("`param.1` is missing"), "{e}");
    }
}
