//! `zlik embed`: sentences or dataset descriptions → an embedding table (docs/text.md).
use crate::device::{Device, DeviceKind};
use crate::text::{dataset_sentences, embed_table, read_sentences, EmbeddingTable, SentenceEncoder};
use anyhow::bail;
use std::path::{Path, PathBuf};

pub struct EmbedArgs {
    pub model: Option<PathBuf>,
    pub sentences: Option<PathBuf>,
    pub dataset: Vec<PathBuf>,
    /// Paraphrases per trial of the datasets (a config's `paraphrases`).
    pub paraphrases: usize,
    pub import: Option<PathBuf>,
    pub import_sentences: Option<PathBuf>,
    pub out: PathBuf,
    pub batch: usize,
    pub device: DeviceKind,
}

pub fn run(a: &EmbedArgs) -> anyhow::Result<()> {
    let mut inputs: Vec<(&str, &Path)> = a.dataset.iter().map(|d| ("--data", d.as_path())).collect();
    inputs.extend(a.sentences.as_deref().map(|p| ("--sentences", p)));
    inputs.extend(a.import.as_deref().map(|p| ("--import", p)));
    inputs.extend(a.import_sentences.as_deref().map(|p| ("--import-sentences", p)));
    crate::util::refuse_overwriting(&[("--out", &a.out)], &inputs)?;
    crate::util::ensure_writable(&a.out)?; // before the encoder runs, not after
    if let Some(src) = &a.import {
        let name = a.model.as_ref().map_or_else(|| stem(src), |m| m.display().to_string());
        let t = EmbeddingTable::import(src, a.import_sentences.as_deref(), &name)?;
        if !a.dataset.is_empty() {
            // Every dataset sentence must be present, else training would fail later.
            t.lookup(&dataset_sentences(&a.dataset, a.paraphrases)?, src)?;
        }
        t.save(&a.out)?;
        println!("{}: imported {} sentences x {} from {}", a.out.display(), t.len(), t.dim, src.display());
        return Ok(());
    }
    let Some(model) = &a.model else {
        bail!("zlik embed needs --encoder DIR (a sentence-transformers folder; `bash scripts/fetch_minilm.sh` prints one) or --import FILE");
    };
    let sentences = match (&a.sentences, a.dataset.is_empty()) {
        (Some(f), true) => read_sentences(f)?,
        (None, false) => dataset_sentences(&a.dataset, a.paraphrases)?,
        _ => bail!("give exactly one of --sentences FILE or --data DIR..."),
    };
    let dev = Device::open(a.device)?;
    let enc = SentenceEncoder::load(model, &dev)?;
    let t0 = std::time::Instant::now();
    let bar = crate::cli::progress(sentences.len() as u64, "embedding");
    let t = embed_table(&enc, model, &sentences, a.batch, &|n| bar.inc(n as u64))?;
    bar.finish_and_clear();
    t.save(&a.out)?;
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{}: {} sentences x {} in {dt:.1} s on {} ({:.0} sentences/s), encoder {}",
        a.out.display(),
        t.len(),
        t.dim,
        dev.name(),
        t.len() as f64 / dt.max(1e-9),
        enc.identity
    );
    Ok(())
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "imported".into())
}
