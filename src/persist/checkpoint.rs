//! Checkpoints (docs/reliability.md, "Checkpoints and other files read"): `safetensors` holding named f32 tensors, with string metadata
//! beside them (config, normalisation statistics, text-encoder identity, trainer state),
//! written atomically so a killed run leaves the previous checkpoint intact.
//!
//! Format 2 (`zlik.checkpoint_format = 2`): a model's tensors under `model.` with the
//! PyTorch `state_dict` names of its module tree (a pre-training run: `text_head.` and
//! `trajectory.`), AdamW moments as `adam.i`, and a CRC-32 of every tensor's bytes in
//! `zlik.crc32`, checked on load. Format 1 (no version key) named tensors `param.i` /
//! `buffer.i` by position in the module order; it still loads, converted by that order.
//! Format 3 adds BatchNorm's `num_batches_tracked` as 0-d int64 tensors (the one
//! non-f32 dtype), as in a PyTorch `state_dict`; format 1 and 2 files load with those
//! counts at 0 and are written back as format 3.
use crate::autograd::Tensor;
use crate::error::{Error, Result};
use crate::nn::{Named, Role};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::Path;

pub const FORMAT_KEY: &str = "zlik.checkpoint_format";
pub const FORMAT: u32 = 3;
const CRC_KEY: &str = "zlik.crc32";

pub struct Checkpoint {
    /// Every tensor as f32 values (counters too: exact below 2^24).
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    /// The tensors stored as int64 in the file (`Role::Counter`).
    pub ints: BTreeSet<String>,
    pub meta: BTreeMap<String, String>,
}

impl Checkpoint {
    pub fn new() -> Self {
        Self { tensors: BTreeMap::new(), ints: BTreeSet::new(), meta: BTreeMap::new() }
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
            return Err(Error::checkpoint(
                path,
                format!(
                    "`{prefix}` holds {count} tensors, the model built from the stored config has {}; \
                 the checkpoint belongs to another model or config",
                    ts.len()
                ),
            ));
        }
        self.take_from(prefix, 0, ts, path)
    }

    /// Overwrite `ts` from `prefix.offset`, `prefix.offset+1`, … (one part of a model).
    pub fn take_from(&self, prefix: &str, offset: usize, ts: &[Tensor], path: &Path) -> Result<()> {
        let count =
            self.tensors.keys().filter(|k| k.rsplit_once('.').is_some_and(|(p, _)| p == prefix)).count();
        if count < offset + ts.len() {
            return Err(Error::checkpoint(
                path,
                format!(
                    "`{prefix}` holds {count} tensors, the model built from the stored config has {}; \
                 the checkpoint belongs to another model or config",
                    ts.len()
                ),
            ));
        }
        for (i, t) in ts.iter().enumerate() {
            let name = format!("{prefix}.{}", offset + i);
            let why = format!("(the file's `{prefix}.*` names have gaps); the checkpoint is corrupt");
            assign_checked((&name, Role::Param), self.tensors.get(&name), t, &why, path)?;
        }
        Ok(())
    }

    /// 1 for a file without a version key, else the stored version (this zlik reads 1, 2).
    pub fn format(&self, path: &Path) -> Result<u32> {
        match self.meta.get(FORMAT_KEY).map(String::as_str) {
            None => Ok(1),
            Some("2") => Ok(2),
            Some("3") => Ok(3),
            Some(v) => Err(Error::checkpoint(
                path,
                format!("checkpoint format {v}; this zlik reads formats 1 to 3, upgrade zlik"),
            )),
        }
    }

    /// Add named tensors (a task's or a module tree's) under their own names.
    pub fn put_named(&mut self, named: &[Named]) -> Result<()> {
        for (n, t, role) in named {
            self.tensors.insert(n.clone(), (t.shape().to_vec(), t.to_vec()?));
            if *role == Role::Counter {
                self.ints.insert(n.clone());
            }
        }
        Ok(())
    }

    /// Overwrite `named` in place. Format 2: by name; a missing tensor, a wrong shape or
    /// an extra tensor under one of `named`'s top-level names is an error naming it.
    /// Format 1: by position (`param.i`, `buffer.i` in `named`'s order); `whole` says
    /// `named` is everything the file holds (a model), not its first part (a text head).
    /// Formats 1 and 2 predate counters: theirs stay as they are (0).
    pub fn take_named(&self, named: &[Named], whole: bool, path: &Path) -> Result<()> {
        let format = self.format(path)?;
        if format == 1 {
            let of = |role| named.iter().filter(|x| x.2 == role).map(|x| x.1.clone()).collect::<Vec<_>>();
            let (params, buffers) = (of(Role::Param), of(Role::Buffer));
            if whole {
                self.take_all("param", &params, path)?;
                return self.take_all("buffer", &buffers, path);
            }
            self.take_from("param", 0, &params, path)?;
            return self.take_from("buffer", 0, &buffers, path);
        }
        for (name, t, role) in named {
            if *role == Role::Counter && format < 3 && !self.tensors.contains_key(name) {
                continue;
            }
            let why = "(the checkpoint belongs to another model or config)";
            assign_checked((name, *role), self.tensors.get(name), t, why, path)?;
        }
        let root = |k: &str| k.split('.').next().unwrap_or("").to_string();
        let roots: BTreeSet<String> = named.iter().map(|x| root(&x.0)).collect();
        let want: HashSet<&str> = named.iter().map(|x| x.0.as_str()).collect();
        if let Some(k) = self.tensors.keys().find(|k| roots.contains(&root(k)) && !want.contains(k.as_str()))
        {
            return Err(Error::checkpoint(
                path,
                format!(
                    "extra tensor `{k}` the model built from the stored config does not have; the \
                 checkpoint belongs to another model or config"
                ),
            ));
        }
        Ok(())
    }

    pub fn meta(&self, key: &str, path: &Path) -> Result<&str> {
        self.meta.get(key).map(String::as_str).ok_or_else(|| {
            Error::checkpoint(path, format!("metadata `{key}` is missing; not a zlik checkpoint?"))
        })
    }

    /// Written as format 2, whatever was loaded: every tensor gets its CRC-32.
    pub fn save(&self, path: &Path) -> Result<()> {
        // The bytes as stored: f32, or int64 for counters.
        let bytes_of: BTreeMap<&str, Vec<u8>> = self
            .tensors
            .iter()
            .map(|(k, (_, v))| {
                let b = if self.ints.contains(k) {
                    v.iter().flat_map(|x| (*x as i64).to_le_bytes()).collect()
                } else {
                    bytemuck::cast_slice(v).to_vec()
                };
                (k.as_str(), b)
            })
            .collect();
        let crcs: BTreeMap<&str, String> =
            bytes_of.iter().map(|(k, b)| (*k, format!("{:08x}", crc32fast::hash(b)))).collect();
        let mut meta: HashMap<String, String> = self.meta.clone().into_iter().collect();
        meta.insert(FORMAT_KEY.into(), FORMAT.to_string());
        meta.insert(CRC_KEY.into(), serde_json::to_string(&crcs).unwrap_or_default());
        let views = self
            .tensors
            .iter()
            .map(|(k, (shape, _))| {
                let dtype = if self.ints.contains(k) { Dtype::I64 } else { Dtype::F32 };
                TensorView::new(dtype, shape.clone(), &bytes_of[k.as_str()])
                    .map(|t| (k.clone(), t))
                    .map_err(|e| Error::checkpoint(path, format!("tensor {k}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let bytes = safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::checkpoint(path, format!("cannot serialise: {e}")))?;
        crate::util::write_atomic(path, &bytes)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::util::read_file(path, "checkpoint", "train one with `zlik train`")?;
        Self::from_bytes(path, &bytes)
    }

    /// [`Checkpoint::load`] on bytes in memory; `path` only names them in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let corrupt = |e: safetensors::SafeTensorError| {
            Error::checkpoint(path, format!("corrupt or truncated checkpoint ({e})"))
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(corrupt)?;
        let st = SafeTensors::deserialize(bytes).map_err(corrupt)?;
        let meta: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        let mut out = Self { tensors: BTreeMap::new(), ints: BTreeSet::new(), meta };
        let crcs: Option<BTreeMap<String, String>> = match out.format(path)? {
            1 => None,
            _ => Some(
                serde_json::from_str(out.meta(CRC_KEY, path)?)
                    .map_err(|e| Error::checkpoint(path, format!("metadata `{CRC_KEY}` unreadable: {e}")))?,
            ),
        };
        for (name, t) in st.tensors() {
            if let Some(crcs) = &crcs {
                let got = format!("{:08x}", crc32fast::hash(t.data()));
                match crcs.get(&name) {
                    Some(want) if *want == got => {}
                    Some(want) => {
                        return Err(Error::checkpoint(
                            path,
                            format!(
                            "tensor `{name}` fails its checksum (stored {want}, computed {got}); the file \
                             is corrupt, use an earlier checkpoint or retrain"
                        ),
                        ))
                    }
                    None => return Err(Error::checkpoint(path, format!("tensor `{name}` has no checksum"))),
                }
            }
            let v: Vec<f32> = match t.dtype() {
                Dtype::F32 => {
                    t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
                }
                // Counters (num_batches_tracked), ours or a PyTorch state_dict's.
                Dtype::I64 => {
                    out.ints.insert(name.clone());
                    t.data()
                        .chunks_exact(8)
                        .map(|b| i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f32)
                        .collect()
                }
                d => {
                    return Err(Error::checkpoint(
                        path,
                        format!("tensor {name} is {d:?}; zlik reads f32 tensors (and int64 counters)"),
                    ))
                }
            };
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::checkpoint(
                    path,
                    format!(
                        "tensor {name} holds a non-finite value at {i}; the run diverged before this save"
                    ),
                ));
            }
            out.tensors.insert(name, (t.shape().to_vec(), v));
        }
        if let Some(missing) = crcs.iter().flatten().map(|(k, _)| k).find(|k| !out.tensors.contains_key(*k)) {
            return Err(Error::checkpoint(path, format!("tensor `{missing}` is listed in the checksums but absent; the file is truncated or edited")));
        }
        Ok(out)
    }
}

/// Copy `stored` (shape, values) into `t`, the one gate every stored tensor passes on its
/// way into a model (checkpoints, resumed runs, imported state dicts): a missing tensor
/// (`why` says what that means here), another shape, a non-finite value, or a counter
/// that is not a whole number in [0, 2^24) is an error naming `name` and `path`.
pub fn assign_checked(
    (name, role): (&str, Role),
    stored: Option<&(Vec<usize>, Vec<f32>)>,
    t: &Tensor,
    why: &str,
    path: &Path,
) -> Result<()> {
    let Some((shape, v)) = stored else {
        return Err(Error::checkpoint(path, format!("tensor `{name}` is missing {why}")));
    };
    if shape != t.shape() {
        return Err(Error::checkpoint(
            path,
            format!("tensor `{name}` has shape {shape:?}, the model expects {:?}", t.shape()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::checkpoint(
            path,
            format!("tensor `{name}` holds {} at element {i}; the weights are unusable", v[i]),
        ));
    }
    // f32 holds every count exactly below 2^24 (the trainer's counts stay far below).
    let count = |x: &f32| *x >= 0.0 && x.fract() == 0.0 && *x < 16_777_216.0;
    if role == Role::Counter {
        if let Some(x) = v.iter().find(|x| !count(x)) {
            return Err(Error::checkpoint(
                path,
                format!("counter `{name}` is {x}; a count is a whole number from 0 to 2^24 - 1"),
            ));
        }
    }
    t.assign(v)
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
    fn format_2_checks_every_tensor_name_shape_and_checksum() {
        let dev = crate::device::Device::cpu();
        let t = |v: Vec<f32>| Tensor::from_vec(v, &[2], &dev).unwrap();
        let named: Vec<Named> = vec![
            ("model.a.weight".into(), t(vec![1.0, 2.0]), Role::Param),
            ("model.a.running_mean".into(), t(vec![3.0, 4.0]), Role::Buffer),
        ];
        let mut c = Checkpoint::new();
        c.put_named(&named).unwrap();
        let dir = std::env::temp_dir().join(format!("zlik-ckpt-v2-{}", std::process::id()));
        let p = dir.join("c.safetensors");
        c.save(&p).unwrap();
        let into: Vec<Named> = named.iter().map(|(n, _, r)| (n.clone(), t(vec![0.0, 0.0]), *r)).collect();
        Checkpoint::load(&p).unwrap().take_named(&into, true, &p).unwrap();
        assert_eq!(into[1].1.to_vec().unwrap(), vec![3.0, 4.0]);
        // A flipped bit in the last tensor's data (the file ends with it).
        let mut bytes = std::fs::read(&p).unwrap();
        let n = bytes.len();
        bytes[n - 2] ^= 0x01;
        let e = Checkpoint::from_bytes(&p, &bytes).err().expect("checksum");
        assert!(matches!(&e, Error::Checkpoint { path, .. } if path == &p), "a Checkpoint error: {e:?}");
        let e = e.to_string();
        assert!(e.contains("fails its checksum") && e.contains("model.a."), "{e}");
        // Missing and extra tensors, by name.
        let e = Checkpoint::load(&p).unwrap().take_named(&into[..1], true, &p).unwrap_err().to_string();
        assert!(e.contains("extra tensor `model.a.running_mean`"), "{e}");
        let more = [into.clone(), vec![("model.b.bias".into(), t(vec![0.0, 0.0]), Role::Param)]].concat();
        let e = Checkpoint::load(&p).unwrap().take_named(&more, true, &p).unwrap_err().to_string();
        assert!(e.contains("`model.b.bias` is missing"), "{e}");
        let mut future = Checkpoint::load(&p).unwrap();
        future.meta.insert(FORMAT_KEY.into(), "4".into());
        assert!(future.format(&p).unwrap_err().to_string().contains("format 4"));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Format 3: a BatchNorm count is a 0-d int64 tensor in the file (what PyTorch's
    /// `load_state_dict(strict=True)` expects); a format-2 file, which has none, loads
    /// with the count left at 0; a format-3 file without it is refused by name.
    #[test]
    fn counters_are_int64_and_older_files_load_without_them() {
        let dev = crate::device::Device::cpu();
        let count = |v: f32| Tensor::from_vec(vec![v], &[], &dev).unwrap();
        let w = Tensor::from_vec(vec![1.0, 2.0], &[2], &dev).unwrap();
        let named: Vec<Named> = vec![
            ("text_head.bn1.weight".into(), w.clone(), Role::Param),
            ("text_head.bn1.num_batches_tracked".into(), count(1234.0), Role::Counter),
        ];
        let mut c = Checkpoint::new();
        c.put_named(&named).unwrap();
        let dir = std::env::temp_dir().join(format!("zlik-ckpt-v3-{}", std::process::id()));
        let p = dir.join("c.safetensors");
        c.save(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let stored = st.tensor("text_head.bn1.num_batches_tracked").unwrap();
        assert_eq!((stored.dtype(), stored.shape()), (Dtype::I64, &[][..]));
        assert_eq!(stored.data(), 1234i64.to_le_bytes());
        let into: Vec<Named> =
            vec![named[0].clone(), ("text_head.bn1.num_batches_tracked".into(), count(0.0), Role::Counter)];
        Checkpoint::load(&p).unwrap().take_named(&into, true, &p).unwrap();
        assert_eq!(into[1].1.to_vec().unwrap(), vec![1234.0]);
        // The same file as format 2 wrote it: no counter.
        let mut old = Checkpoint::load(&p).unwrap();
        old.tensors.remove("text_head.bn1.num_batches_tracked");
        old.meta.insert(FORMAT_KEY.into(), "2".into());
        let fresh = count(0.0);
        let into2: Vec<Named> = vec![
            named[0].clone(),
            ("text_head.bn1.num_batches_tracked".into(), fresh.clone(), Role::Counter),
        ];
        old.take_named(&into2, true, &p).unwrap();
        assert_eq!(fresh.to_vec().unwrap(), vec![0.0]);
        old.meta.insert(FORMAT_KEY.into(), "3".into());
        let e = old.take_named(&into2, true, &p).unwrap_err().to_string();
        assert!(e.contains("`text_head.bn1.num_batches_tracked` is missing"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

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
