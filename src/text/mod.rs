//! Text embeddings (docs/text.md): a BERT-family sentence encoder on our own ops, the
//! embedding table format, and import of vectors computed elsewhere.
mod bert;
mod table;

pub use bert::SentenceEncoder;
pub use table::{parse_npy, read_sentences, EmbeddingTable};

use crate::error::Result;
use std::collections::BTreeSet;
use std::path::Path;

/// Unique damage descriptions of one or more datasets (a dataset folder holding shards,
/// or a folder of sets, each holding shards), sorted so tables are reproducible.
pub fn dataset_descriptions(dirs: &[impl AsRef<Path>]) -> Result<Vec<String>> {
    dataset_sentences(dirs, 0)
}

/// The unique descriptions of every trial under `dirs`, each with `k` paraphrases of its
/// health (`sim::describe::with_paraphrases`; 0: the stored descriptions only).
pub fn dataset_sentences(dirs: &[impl AsRef<Path>], k: usize) -> Result<Vec<String>> {
    let mut out = BTreeSet::new();
    for d in dirs {
        for set in crate::data::shard_sets(d.as_ref())? {
            let (trials, problems) = crate::data::shard::read_dir(&set, crate::data::RATE_HZ)?;
            crate::data::report_problems(&problems);
            for m in trials.iter().map(|t| &t.meta) {
                out.extend(crate::sim::describe::with_paraphrases(&m.description, &m.health, &m.trial_id, k));
                // What the monitor said before a mid-drive onset is told to models too.
                out.extend(m.onset.as_ref().map(|o| o.description_before.clone()));
            }
        }
    }
    Ok(out.into_iter().collect())
}

/// Embed `sentences` with `enc` into a table that records the encoder folder `model`
/// (so a checkpoint can embed unseen sentences later).
pub fn embed_table(
    enc: &SentenceEncoder,
    model: &Path,
    sentences: &[String],
    batch: usize,
    progress: &dyn Fn(usize),
) -> Result<EmbeddingTable> {
    let v = enc.embed(sentences, batch, progress)?;
    let mut t = EmbeddingTable::new(&enc.identity, enc.dim);
    t.source.insert("model_path".into(), crate::util::absolute(model));
    t.source.insert("model_content".into(), enc.content.clone());
    for (i, s) in sentences.iter().enumerate() {
        t.push(s, &v[i * enc.dim..(i + 1) * enc.dim])?;
    }
    Ok(t)
}
