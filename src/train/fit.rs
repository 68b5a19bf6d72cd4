//! The training loop shared by every model and by VICReg pre-training: AdamW with a
//! cosine schedule and global-norm clipping, validation each epoch with early stopping,
//! a progress bar, `metrics.jsonl` + `curves.png`, and atomic checkpoints from which a
//! killed run resumes bit-identically (weights, moments, BatchNorm statistics, the
//! schedule position and the batch order are all restored).
use super::checkpoint::Checkpoint;
use crate::autograd::Tensor;
use crate::data::window::Batch;
use crate::error::{Error, Result};
use crate::models::config::TrainConfig;
use crate::models::Ctx;
use crate::nn::AdamW;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What the loop trains: a loss over batches plus a validation score.
pub trait Task {
    /// Every tensor saved in a checkpoint, named (`model.…`, or `text_head.…` and
    /// `trajectory.…`) in a fixed order.
    fn tensors(&self) -> Vec<crate::nn::Named>;
    fn params(&self) -> Vec<Tensor> {
        self.tensors().into_iter().filter(|x| x.2 == crate::nn::Role::Param).map(|x| x.1).collect()
    }
    fn buffers(&self) -> Vec<Tensor> {
        self.tensors().into_iter().filter(|x| x.2 == crate::nn::Role::Buffer).map(|x| x.1).collect()
    }
    fn batches_per_epoch(&self) -> usize;
    /// The training batches of `epoch`, in an order fixed by (seed, epoch).
    fn epoch(&self, epoch: usize) -> Box<dyn Iterator<Item = Batch> + '_>;
    fn loss(&self, batch: &Batch, ctx: &Ctx) -> Result<Tensor>;
    /// Mean validation loss, or `None` without a validation split.
    fn validate(&self) -> Result<Option<f64>>;
    /// Whether `best.safetensors` follows the validation loss (else: the final weights).
    fn select_on_validation(&self) -> bool {
        true
    }
    /// Fixed tensors saved beside the trained ones (not trained, not restored on resume).
    fn extra(&self) -> &[Extra] {
        &[]
    }
    /// Metadata stored with every checkpoint (config, normaliser, encoder identity).
    fn describe(&self) -> BTreeMap<String, String>;
}

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct EpochRecord {
    pub epoch: usize,
    pub step: usize,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
    pub seconds: f64,
}

/// Whether `run_dir` holds a finished run: its checkpoint's trainer state says so (an
/// unreadable or missing checkpoint is not finished, so the stage reruns or resumes).
pub fn is_finished(run_dir: &Path) -> bool {
    Checkpoint::load(&run_dir.join(CHECKPOINT))
        .ok()
        .and_then(|c| c.meta.get("state").and_then(|s| serde_json::from_str::<TrainState>(s).ok()))
        .is_some_and(|s| s.finished)
}

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    pub step: usize,
    pub epoch: usize,
    pub batch_in_epoch: usize,
    pub adam_t: u32,
    pub best_val: Option<f64>,
    pub bad_epochs: usize,
    pub finished: bool,
    /// Losses of the current epoch so far (for its mean).
    pub epoch_losses: Vec<f32>,
    pub epochs: Vec<EpochRecord>,
}

impl TrainState {
    /// A state this trainer can have written for `epochs` epochs of `bpe` batches: the
    /// counters within the plan and agreeing with each other, the losses finite.
    fn check(&self, epochs: usize, bpe: usize) -> std::result::Result<(), String> {
        let planned = epochs * bpe;
        let losses_finite = self.epoch_losses.iter().all(|x| x.is_finite())
            && self.best_val.is_none_or(f64::is_finite)
            && self.epochs.iter().all(|e| e.train_loss.is_finite() && e.val_loss.is_none_or(f64::is_finite));
        let why = if self.step > planned {
            format!("step {} is past the {planned} steps of the config's plan", self.step)
        } else if self.epoch > epochs || self.batch_in_epoch > bpe {
            format!(
                "epoch {} batch {} is outside {epochs} epochs of {bpe} batches",
                self.epoch, self.batch_in_epoch
            )
        } else if self.step > self.epoch * bpe + self.batch_in_epoch || self.step < self.batch_in_epoch {
            format!(
                "step {} cannot follow epoch {} batch {} at {bpe} batches per epoch",
                self.step, self.epoch, self.batch_in_epoch
            )
        } else if self.adam_t as usize > self.step {
            format!("the optimiser has taken {} steps, the trainer {}", self.adam_t, self.step)
        } else if !losses_finite {
            "a recorded loss is not finite".to_string()
        } else {
            return Ok(());
        };
        Err(why)
    }
}

/// A tensor saved as is: name, shape, values.
pub type Extra = crate::nn::Named;

pub struct FitOptions {
    pub run_dir: PathBuf,
    pub resume: bool,
    /// Stop (as if killed) after this many steps, having saved a checkpoint (tests).
    pub stop_after: Option<usize>,
    /// Makes the progress bar (`len`, label); the CLI passes its own, library callers
    /// `None` (no bar).
    pub progress: Option<ProgressBarFn>,
}

pub use crate::util::ProgressBarFn;

pub use crate::persist::{BEST, CHECKPOINT};

fn cosine_lr(base: f32, step: usize, total: usize) -> f32 {
    let t = step as f64 / total.max(1) as f64;
    (base as f64 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())) as f32
}

fn step_seed(seed: u64, step: usize) -> u32 {
    crate::rng::pcg((seed as u32) ^ (step as u32).wrapping_mul(0x9E37_79B9))
}

fn save(task: &dyn Task, opt: &AdamW, st: &TrainState, path: &Path, full: bool) -> Result<()> {
    let mut c = Checkpoint::new();
    c.put_named(&task.tensors())?;
    c.put_named(task.extra())?;
    if full {
        c.put_all("adam", &opt.moments())?;
    }
    c.meta = task.describe();
    c.meta.insert("state".into(), serde_json::to_string(st).unwrap_or_default());
    c.save(path)
}

/// Config keys that may change between a run and its resumption: they only decide what
/// is written and when, not what is learnt.
const RESUME_MAY_DIFFER: [&str; 2] = ["log_every", "checkpoint_every"];

/// A resumed run must train the same model on the same data the same way: every piece of
/// the stored description (config keys, model kind, normaliser = the data, tables) must
/// match the current one. The error names each differing key.
fn check_resume(
    stored: &BTreeMap<String, String>,
    now: &BTreeMap<String, String>,
    path: &Path,
) -> Result<()> {
    let mut diff = Vec::new();
    let keys: std::collections::BTreeSet<&String> = stored.keys().chain(now.keys()).collect();
    // `zlik.*` keys describe the file (format, checksums), not the run; the embedded
    // damage rows and text head follow from the tables compared here, and a run started
    // before format 2 lacks them.
    let derived =
        |k: &str| k == "state" || k == "text_head" || k.starts_with("zlik.") || k.starts_with("damage.");
    for k in keys.into_iter().filter(|k| !derived(k)) {
        let (a, b) = (stored.get(k), now.get(k));
        if a == b {
            continue;
        }
        match (k.as_str(), a, b) {
            ("config", Some(a), Some(b)) => diff.extend(config_diff(a, b)),
            ("normalizer", ..) => diff.push("the training data (its normalisation statistics differ)".into()),
            _ => diff.push(format!("`{k}` ({} → {})", short(a), short(b))),
        }
    }
    if diff.is_empty() {
        return Ok(());
    }
    Err(Error::checkpoint(
        path,
        format!(
            "cannot resume with another setup, it differs in {}; resume with the run's own \
         config and data, or start a new run (another --name)",
            diff.join(", ")
        ),
    ))
}

fn short(v: Option<&String>) -> String {
    match v {
        None => "absent".into(),
        Some(s) if s.chars().count() > 40 => format!("{}…", s.chars().take(40).collect::<String>()),
        Some(s) => s.clone(),
    }
}

/// `[section] key (old → new)` for every differing config value but RESUME_MAY_DIFFER.
fn config_diff(a: &str, b: &str) -> Vec<String> {
    let (Ok(a), Ok(b)) = (a.parse::<toml::Table>(), b.parse::<toml::Table>()) else {
        return vec!["the config (unreadable)".into()];
    };
    let mut out = Vec::new();
    let empty = toml::Table::new();
    let sections: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for s in sections {
        let sa = a.get(s).and_then(|v| v.as_table()).unwrap_or(&empty);
        let sb = b.get(s).and_then(|v| v.as_table()).unwrap_or(&empty);
        let keys: std::collections::BTreeSet<&String> = sa.keys().chain(sb.keys()).collect();
        for k in keys.into_iter().filter(|k| !RESUME_MAY_DIFFER.contains(&k.as_str())) {
            let (x, y) = (sa.get(k), sb.get(k));
            if x != y {
                let show = |v: Option<&toml::Value>| v.map_or("absent".to_string(), |v| v.to_string());
                out.push(format!("[{s}] {k} ({} → {})", show(x), show(y)));
            }
        }
    }
    out
}

/// Train to the end (or resume and finish); returns the final state.
pub fn fit(task: &dyn Task, cfg: &TrainConfig, o: &FitOptions) -> Result<TrainState> {
    std::fs::create_dir_all(&o.run_dir).map_err(Error::io(&o.run_dir, "cannot create the run folder"))?;
    // Held to the end of this function: one trainer per run folder.
    let _lock = super::guard::RunLock::acquire(&o.run_dir)?;
    for p in super::guard::remove_stale_temp_files(&o.run_dir) {
        log::info!("removed {}, a temp file left by an interrupted write", p.display());
    }
    let ckpt_path = o.run_dir.join(CHECKPOINT);
    let mut opt = AdamW::new(task.params(), cfg.lr, cfg.weight_decay)?;
    opt.h.max_norm = cfg.clip;
    let mut st = TrainState::default();
    if o.resume && ckpt_path.exists() {
        let c = Checkpoint::load(&ckpt_path)?;
        check_resume(&c.meta, &task.describe(), &ckpt_path)?;
        c.take_named(&task.tensors(), true, &ckpt_path)?;
        c.take_all("adam", &opt.moments(), &ckpt_path)?;
        st = serde_json::from_str(c.meta("state", &ckpt_path)?)
            .map_err(|e| Error::checkpoint(&ckpt_path, format!("trainer state unreadable: {e}")))?;
        opt.h.t = st.adam_t;
        log::info!("resumed {} at step {} (epoch {})", ckpt_path.display(), st.step, st.epoch);
    } else if ckpt_path.exists() && !o.resume {
        return Err(Error::Invalid(format!(
            "{} exists; pass --resume to continue that run or choose another --name",
            ckpt_path.display()
        )));
    }
    let bpe = task.batches_per_epoch();
    if bpe == 0 {
        return Err(Error::Invalid(
            "no training windows: the training split is empty or trials are shorter than H + P".into(),
        ));
    }
    if o.resume {
        st.check(cfg.epochs, bpe).map_err(|e| {
            Error::checkpoint(&ckpt_path, format!("trainer state: {e}; the checkpoint is corrupt or edited"))
        })?;
    }
    let total = match cfg.max_steps {
        0 => cfg.epochs * bpe,
        m => m.min(cfg.epochs * bpe),
    };
    log::info!(
        "{bpe} batches per epoch x {} epochs = {} steps planned; this run: {total}",
        cfg.epochs,
        cfg.epochs * bpe
    );
    let mut log = Metrics::open(&o.run_dir, st.step)?;
    let bar = o.progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(total as u64, "train"));
    bar.set_position(st.step as u64);
    let (mut pending, mut t_log, mut n_log) = (Vec::<Tensor>::new(), Instant::now(), 0usize);
    let mut t_epoch = Instant::now();
    while !st.finished && st.epoch < cfg.epochs && st.step < total {
        for batch in task.epoch(st.epoch).skip(st.batch_in_epoch) {
            if st.step >= total {
                break;
            }
            opt.h.lr = cosine_lr(cfg.lr, st.step, total);
            opt.zero_grad();
            let loss = task.loss(&batch, &Ctx::train(step_seed(cfg.seed, st.step)))?;
            loss.backward()?;
            opt.step()?;
            pending.push(loss.detach());
            n_log += batch.size;
            st.step += 1;
            st.batch_in_epoch += 1;
            st.adam_t = opt.h.t;
            let interrupted = super::guard::interrupted();
            let stopping = o.stop_after == Some(st.step) || interrupted;
            if st.step % cfg.log_every.max(1) == 0 || st.step % cfg.checkpoint_every.max(1) == 0 || stopping {
                let vals = pending.drain(..).map(|t| t.item()).collect::<Result<Vec<f32>>>()?;
                if let Some(bad) = vals.iter().position(|v| !v.is_finite()) {
                    return Err(Error::Invalid(format!(
                        "training loss became non-finite at step {}; lower [train] lr or rerun with \
                         ZLIK_CHECK_NAN=1 to name the first op",
                        st.step - vals.len() + bad + 1
                    )));
                }
                let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / vals.len().max(1) as f64;
                st.epoch_losses.extend(&vals);
                let sps = n_log as f64 / t_log.elapsed().as_secs_f64().max(1e-9);
                log.train(st.step, st.epoch, mean, opt.h.lr, sps)?;
                bar.set_message(format!("loss {mean:.4}  lr {:.2e}  {sps:.0} samples/s", opt.h.lr));
                (t_log, n_log) = (Instant::now(), 0);
            }
            bar.set_position(st.step as u64);
            if st.step % cfg.checkpoint_every.max(1) == 0 || stopping {
                save(task, &opt, &st, &ckpt_path, true)?;
                super::guard::hold_if_asked(&o.run_dir, st.step);
            }
            if interrupted {
                bar.abandon();
                return Err(Error::Interrupted(format!(
                    "interrupted at step {}; {} is saved, continue with --resume",
                    st.step,
                    ckpt_path.display()
                )));
            }
            if stopping {
                bar.abandon();
                return Ok(st);
            }
        }
        // End of epoch: the rest of its losses, validation, early stopping.
        let vals = pending.drain(..).map(|t| t.item()).collect::<Result<Vec<f32>>>()?;
        st.epoch_losses.extend(&vals);
        let train_loss =
            st.epoch_losses.iter().map(|&v| v as f64).sum::<f64>() / st.epoch_losses.len().max(1) as f64;
        let val = task.validate()?;
        let rec = EpochRecord {
            epoch: st.epoch,
            step: st.step,
            train_loss,
            val_loss: val,
            seconds: t_epoch.elapsed().as_secs_f64(),
        };
        log.epoch(&rec)?;
        bar.suspend(|| {
            log::info!(
                "epoch {:>3}  step {:>6}  train {:.4}  val {}  ({:.0} s)",
                rec.epoch,
                rec.step,
                rec.train_loss,
                val.map_or("-".into(), |v| format!("{v:.4}")),
                rec.seconds
            )
        });
        st.epochs.push(rec);
        match (val.filter(|_| task.select_on_validation()), st.best_val) {
            (Some(v), best) if best.is_none_or(|b| v < b) => {
                st.best_val = Some(v);
                st.bad_epochs = 0;
                save(task, &opt, &st, &o.run_dir.join(BEST), false)?;
            }
            (Some(_), _) => st.bad_epochs += 1,
            (None, _) => {}
        }
        if cfg.patience > 0 && st.bad_epochs >= cfg.patience {
            st.finished = true;
        }
        st.epoch += 1;
        st.batch_in_epoch = 0;
        st.epoch_losses.clear();
        t_epoch = Instant::now();
        save(task, &opt, &st, &ckpt_path, true)?;
        super::guard::hold_if_asked(&o.run_dir, st.step);
    }
    st.finished = true;
    save(task, &opt, &st, &ckpt_path, true)?;
    if st.best_val.is_none() || !task.select_on_validation() {
        save(task, &opt, &st, &o.run_dir.join(BEST), false)?;
    }
    bar.finish_and_clear();
    log.draw_curves(&o.run_dir)?;
    Ok(st)
}

/// `metrics.jsonl`: one line per log interval (`"kind":"train"`) and per epoch
/// (`"kind":"epoch"`). A resumed run drops lines written after its checkpoint.
struct Metrics {
    file: std::fs::File,
    path: PathBuf,
}

impl Metrics {
    fn open(dir: &Path, resume_step: usize) -> Result<Self> {
        let path = dir.join("metrics.jsonl");
        let keep: Vec<String> = std::fs::read_to_string(&path)
            .unwrap_or_default()
            .lines()
            .filter(|l| {
                resume_step > 0
                    && serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v["step"].as_u64())
                        .is_some_and(|s| s as usize <= resume_step)
            })
            .map(|l| format!("{l}\n"))
            .collect();
        crate::util::write_atomic(&path, keep.concat().as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(Error::io(&path, "cannot open the metrics log"))?;
        Ok(Self { file, path })
    }

    fn line(&mut self, v: serde_json::Value) -> Result<()> {
        writeln!(self.file, "{v}").map_err(Error::io(&self.path, "cannot append to the metrics log"))
    }

    fn train(&mut self, step: usize, epoch: usize, loss: f64, lr: f32, sps: f64) -> Result<()> {
        self.line(serde_json::json!({"kind": "train", "step": step, "epoch": epoch, "loss": loss,
            "lr": lr, "samples_per_s": sps}))
    }

    fn epoch(&mut self, r: &EpochRecord) -> Result<()> {
        self.line(serde_json::json!({"kind": "epoch", "step": r.step, "epoch": r.epoch,
            "train_loss": r.train_loss, "val_loss": r.val_loss, "seconds": r.seconds}))
    }

    fn draw_curves(&self, dir: &Path) -> Result<()> {
        let text = std::fs::read_to_string(&self.path).unwrap_or_default();
        let (mut train, mut val) = (vec![], vec![]);
        for v in text.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()) {
            let step = v["step"].as_f64().unwrap_or(0.0);
            match v["kind"].as_str() {
                Some("train") => train.extend(v["loss"].as_f64().map(|l| (step, l))),
                Some("epoch") => val.extend(v["val_loss"].as_f64().map(|l| (step, l))),
                _ => {}
            }
        }
        let title = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let Err(e) = crate::report::curves::draw(&dir.join("curves.png"), &title, &train, &val) {
            log::warn!("curves.png skipped: {e}");
        }
        Ok(())
    }
}
