//! The embedding table of docs/text.md: `safetensors` with one tensor `embeddings` [N, dim]
//! f32 (rows L2-normalised) and metadata `sentences` (JSON array, row order), `encoder`
//! (identity of the model that made the vectors) and `dim`.
use crate::error::{Error, Result};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;

pub const TENSOR: &str = "embeddings";

#[derive(Clone, Debug, PartialEq)]
pub struct EmbeddingTable {
    pub encoder: String,
    pub dim: usize,
    pub sentences: Vec<String>,
    /// Row-major [N, dim].
    pub vectors: Vec<f32>,
    /// Where the vectors came from, stored as metadata `source.<key>`: `model_path` (the
    /// encoder folder of a sentence table), `pretrain` and `sentence_table` (a z_x table),
    /// so a checkpoint can find its way back to an encoder for unseen sentences.
    pub source: std::collections::BTreeMap<String, String>,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> Error {
    Error::checkpoint(path, format!("{what}"))
}

fn sources(meta: &HashMap<String, String>) -> std::collections::BTreeMap<String, String> {
    meta.iter().filter_map(|(k, v)| k.strip_prefix("source.").map(|k| (k.to_string(), v.clone()))).collect()
}

impl EmbeddingTable {
    pub fn new(encoder: &str, dim: usize) -> Self {
        Self {
            encoder: encoder.to_string(),
            dim,
            sentences: vec![],
            vectors: vec![],
            source: Default::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.sentences.len()
    }
    pub fn is_empty(&self) -> bool {
        self.sentences.is_empty()
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.dim..(i + 1) * self.dim]
    }

    /// Append a row, L2-normalising it (an all-zero vector stays zero).
    pub fn push(&mut self, sentence: &str, v: &[f32]) -> Result<()> {
        if v.len() != self.dim {
            return Err(Error::Invalid(format!(
                "embedding of {sentence:?} has {} values, the table holds {}-d vectors",
                v.len(),
                self.dim
            )));
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(Error::Invalid(format!("embedding of {sentence:?} has a non-finite value at {i}")));
        }
        let n = v.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
        let s = if n > 0.0 { 1.0 / n } else { 0.0 };
        self.sentences.push(sentence.to_string());
        self.vectors.extend(v.iter().map(|x| (*x as f64 * s) as f32));
        Ok(())
    }

    /// Append a row as is (z_x tables: the model's own scale matters).
    pub fn push_raw(&mut self, sentence: &str, v: &[f32]) -> Result<()> {
        if v.len() != self.dim || v.iter().any(|x| !x.is_finite()) {
            return Err(Error::Invalid(format!("vector of {sentence:?}: wrong width or non-finite")));
        }
        self.sentences.push(sentence.to_string());
        self.vectors.extend_from_slice(v);
        Ok(())
    }

    /// Sentence → row index.
    pub fn index(&self) -> HashMap<&str, usize> {
        self.sentences.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect()
    }

    /// Rows for `wanted`, in order; a sentence the table lacks is an error naming it.
    pub fn lookup(&self, wanted: &[String], table_path: &Path) -> Result<Vec<f32>> {
        let idx = self.index();
        let mut out = Vec::with_capacity(wanted.len() * self.dim);
        for w in wanted {
            let Some(&i) = idx.get(w.as_str()) else {
                return Err(bad(
                    table_path,
                    format!(
                        "description {w:?} is not in the embedding table; rebuild it with \
                         `zlik embed --encoder DIR --data ... --out {}`",
                        table_path.display()
                    ),
                ));
            };
            out.extend_from_slice(self.row(i));
        }
        Ok(out)
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(&self.vectors);
        let view = TensorView::new(Dtype::F32, vec![self.len(), self.dim], bytes)
            .map_err(|e| bad(path, format!("cannot build tensor: {e}")))?;
        let mut meta = HashMap::from([
            ("sentences".to_string(), serde_json::to_string(&self.sentences).unwrap_or_default()),
            ("encoder".to_string(), self.encoder.clone()),
            ("dim".to_string(), self.dim.to_string()),
        ]);
        meta.extend(self.source.iter().map(|(k, v)| (format!("source.{k}"), v.clone())));
        let data = safetensors::serialize([(TENSOR, view)], Some(meta))
            .map_err(|e| bad(path, format!("cannot serialise: {e}")))?;
        crate::util::write_atomic(path, &data)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::util::read_file(path, "embedding table", "make one with `zlik embed`")?;
        let (_, meta) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| bad(path, format!("not a safetensors file ({e})")))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| bad(path, format!("not a safetensors file ({e})")))?;
        let t = st
            .tensor(TENSOR)
            .map_err(|_| bad(path, format!("no tensor `{TENSOR}`; is this an embedding table?")))?;
        if t.dtype() != Dtype::F32 || t.shape().len() != 2 {
            return Err(bad(
                path,
                format!("`{TENSOR}` must be 2-D f32, found {:?} {:?}", t.dtype(), t.shape()),
            ));
        }
        let (n, dim) = (t.shape()[0], t.shape()[1]);
        let m = meta.metadata().clone().unwrap_or_default();
        let sentences: Vec<String> = m
            .get("sentences")
            .ok_or_else(|| bad(path, "metadata key `sentences` is missing"))
            .and_then(|s| {
                serde_json::from_str(s).map_err(|e| {
                    bad(path, format!("metadata `sentences` is not a JSON array of strings: {e}"))
                })
            })?;
        if sentences.len() != n {
            return Err(bad(path, format!("{} sentences in the metadata but {n} rows", sentences.len())));
        }
        let vectors: Vec<f32> =
            t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(i) = vectors.iter().position(|x| !x.is_finite()) {
            return Err(bad(path, format!("row {} holds a non-finite value", i / dim.max(1))));
        }
        let encoder = m.get("encoder").cloned().unwrap_or_else(|| "unknown".into());
        Ok(Self { encoder, dim, sentences, vectors, source: sources(&m) })
    }

    /// The `source.*` provenance of the table at `path`, from its header alone (a
    /// sentence table can be large; a checkpoint only needs its encoder folder).
    pub fn read_source(path: &Path) -> Result<std::collections::BTreeMap<String, String>> {
        use std::io::Read;
        let not_table = |e: &dyn std::fmt::Display| bad(path, format!("not a safetensors file ({e})"));
        let mut f = std::fs::File::open(path).map_err(|e| bad(path, format!("cannot open ({e})")))?;
        let mut len = [0u8; 8];
        f.read_exact(&mut len).map_err(|e| not_table(&e))?;
        let n = u64::from_le_bytes(len);
        if n > 100 << 20 {
            return Err(not_table(&format!("header of {n} bytes")));
        }
        let mut header = vec![0u8; n as usize];
        f.read_exact(&mut header).map_err(|e| not_table(&e))?;
        let h: serde_json::Value = serde_json::from_slice(&header).map_err(|e| not_table(&e))?;
        let m: HashMap<String, String> =
            serde_json::from_value(h["__metadata__"].clone()).unwrap_or_default();
        Ok(sources(&m))
    }

    /// Precomputed vectors from elsewhere: a table (`.safetensors`) as written by
    /// `scripts/embed_with_sentence_transformers.py`, or a 2-D `.npy` plus a sentence list
    /// (`.json` array or `.txt` one per line). Rows are re-normalised.
    pub fn import(vectors: &Path, sentences: Option<&Path>, encoder: &str) -> Result<Self> {
        let is_npy = vectors.extension().is_some_and(|e| e == "npy");
        let (rows, dim, data, names) = if is_npy {
            let Some(sp) = sentences else {
                return Err(bad(vectors, "a .npy import needs --import-sentences FILE (.json or .txt)"));
            };
            let (shape, data) = read_npy(vectors)?;
            (shape.0, shape.1, data, read_sentences(sp)?)
        } else {
            let t = Self::load(vectors)?;
            (t.len(), t.dim, t.vectors, t.sentences)
        };
        if names.len() != rows {
            return Err(bad(vectors, format!("{rows} vectors but {} sentences", names.len())));
        }
        if rows == 0 || dim == 0 {
            return Err(bad(vectors, format!("an empty table ([{rows}, {dim}]); nothing to import")));
        }
        let mut out = Self::new(encoder, dim);
        for (i, s) in names.iter().enumerate() {
            out.push(s, &data[i * dim..(i + 1) * dim])?;
        }
        Ok(out)
    }
}

/// `.txt`: one sentence per line (blank lines skipped); `.json`: an array of strings,
/// where every string, empty included, is a sentence.
pub fn read_sentences(path: &Path) -> Result<Vec<String>> {
    let text =
        std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read sentences ({e})")))?;
    let sentences: Vec<String> = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text)
            .map_err(|e| bad(path, format!("expected a JSON array of strings: {e}")))?
    } else {
        text.lines().filter(|l| !l.trim().is_empty()).map(str::to_string).collect()
    };
    if sentences.is_empty() {
        return Err(bad(path, "holds no sentences; a table needs at least one"));
    }
    Ok(sentences)
}

/// A 2-D little-endian f32 or f64 C-order `.npy` (format 1.0–3.0).
fn read_npy(path: &Path) -> Result<((usize, usize), Vec<f32>)> {
    let b = std::fs::read(path).map_err(|e| bad(path, format!("cannot read ({e})")))?;
    parse_npy(path, &b)
}

/// [`read_npy`] on bytes in memory; `path` only names them in errors. Shapes are
/// checked against the bytes present before anything is allocated.
pub fn parse_npy(path: &Path, b: &[u8]) -> Result<((usize, usize), Vec<f32>)> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err(bad(path, "not a .npy file (magic missing)"));
    }
    let (hlen, start): (usize, usize) = if b[6] == 1 {
        (u16::from_le_bytes([b[8], b[9]]) as usize, 10)
    } else if b.len() >= 12 {
        (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
    } else {
        return Err(bad(path, "truncated .npy header"));
    };
    let header =
        b.get(start..start.saturating_add(hlen)).ok_or_else(|| bad(path, "truncated .npy header"))?;
    let header = String::from_utf8_lossy(header);
    let wide = if header.contains("'<f4'") {
        false
    } else if header.contains("'<f8'") {
        true
    } else {
        return Err(bad(path, format!("dtype must be <f4 or <f8, header {header}")));
    };
    if header.contains("'fortran_order': True") {
        return Err(bad(path, "Fortran-order arrays are not supported; save with np.ascontiguousarray"));
    }
    let shape_txt = header.split("'shape':").nth(1).and_then(|s| s.split(')').next()).unwrap_or("");
    let dims: Vec<usize> =
        shape_txt.trim_start_matches([' ', '(']).split(',').filter_map(|x| x.trim().parse().ok()).collect();
    let [n, d] = dims[..] else {
        return Err(bad(path, format!("expected a 2-D array [N, dim], header {header}")));
    };
    let body = &b[start + hlen..];
    let width = if wide { 8 } else { 4 };
    if n.checked_mul(d).and_then(|x| x.checked_mul(width)) != Some(body.len()) {
        return Err(bad(path, format!("{} data bytes for shape [{n}, {d}]", body.len())));
    }
    let data = if wide {
        body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32).collect()
    } else {
        body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    };
    Ok(((n, d), data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_round_trips_and_normalises() {
        let dir = std::env::temp_dir().join(format!("zlik-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.safetensors");
        let mut t = EmbeddingTable::new("test-enc", 3);
        t.source.insert("model_path".into(), "/models/enc".into());
        t.push("a", &[3.0, 0.0, 4.0]).unwrap();
        t.push("", &[0.0, 0.0, 0.0]).unwrap();
        t.push("über", &[1.0, 1.0, 1.0]).unwrap();
        t.save(&p).unwrap();
        let u = EmbeddingTable::load(&p).unwrap();
        assert_eq!(u, t);
        assert_eq!(EmbeddingTable::read_source(&p).unwrap(), t.source, "provenance from the header alone");
        assert!(EmbeddingTable::read_source(&dir.join("none")).is_err());
        assert_eq!(u.row(0), &[0.6, 0.0, 0.8]);
        let got = u.lookup(&["über".into(), "a".into()], &p).unwrap();
        assert_eq!(got.len(), 6);
        let err = u.lookup(&["missing one".into()], &p).unwrap_err().to_string();
        assert!(err.contains("missing one") && err.contains("zlik embed"), "{err}");
        assert!(t.push("x", &[1.0, f32::NAN, 0.0]).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn npy_import_reads_f4_and_f8() {
        let dir = std::env::temp_dir().join(format!("zlik-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (descr, width) in [("<f4", 4), ("<f8", 8)] {
            let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': (2, 2), }}");
            let mut h = header.into_bytes();
            while (h.len() + 11) % 64 != 0 {
                h.push(b' ');
            }
            h.push(b'\n');
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend((h.len() as u16).to_le_bytes());
            b.extend(h);
            for x in [1.0f64, 0.0, 0.0, 2.0] {
                if width == 4 {
                    b.extend((x as f32).to_le_bytes());
                } else {
                    b.extend(x.to_le_bytes());
                }
            }
            let p = dir.join("v.npy");
            std::fs::write(&p, b).unwrap();
            let s = dir.join("s.json");
            std::fs::write(&s, r#"["one", "two"]"#).unwrap();
            let t = EmbeddingTable::import(&p, Some(&s), "ext").unwrap();
            assert_eq!(t.vectors, vec![1.0, 0.0, 0.0, 1.0]);
            assert_eq!(t.sentences, vec!["one", "two"]);
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_overflowing_npy_shape_and_an_empty_sentence_file_are_errors() {
        let header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 8), }\n";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((header.len() as u16).to_le_bytes());
        b.extend(header);
        b.extend([0u8; 16]);
        let e = parse_npy(Path::new("v.npy"), &b).unwrap_err().to_string();
        assert!(e.contains("v.npy") && e.contains("data bytes"), "{e}");
        let dir = std::env::temp_dir().join(format!("zlik-empty-sentences-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text) in [("s.txt", "\n  \n"), ("s.json", "[]")] {
            std::fs::write(dir.join(name), text).unwrap();
            let e = read_sentences(&dir.join(name)).unwrap_err().to_string();
            assert!(e.contains("no sentences"), "{e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
